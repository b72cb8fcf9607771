"""The ros2_control parameter file of a fitted controller (:func:`parameter_file`): one node,
written by the YAML serializer, with comment lines above it."""

from __future__ import annotations

import yaml

from calib import __version__
from calib.export.controller import CONTROLLER_TYPE
from calib.export.values import DEFAULT_CONTROLLER_NAME, ControllerFit
from calib.ros_names import comment_text, node_key


def parameter_file(fit: ControllerFit, controller_name: str = DEFAULT_CONTROLLER_NAME, *,
                   source: str = "", robot_name: str = "") -> str:
    """The text of the ROS 2 parameter file: a comment header, then the YAML of the parameters.

    The parameters are written by the YAML serializer; the header's lines are ``# `` comments
    whose every non-printable character (line breaks, tabs ...) is escaped
    (:func:`calib.ros_names.comment_text`), so no name or path can end a comment. The header
    says where the file came from, how ``controller_manager``'s tools find the node key, the
    ``update_rate`` the fit and the covariances assumed, the joints to reverse, the leftover
    and any warning.

    Parameters
    ----------
    fit : ControllerFit
    controller_name : str
        The controller's node name, optionally namespaced (:func:`calib.ros_names.node_key`).
    source : str, optional
        The calibration file, for the header.
    robot_name : str, optional
        The calibration's robot name, for the header.

    Returns
    -------
    str
        Parses (``yaml.safe_load``) as one mapping with exactly one key, the node key.

    Raises
    ------
    InputError
        A controller or wheel name that breaks ROS's naming rules.
    """
    node = node_key(controller_name)
    params = fit.params.ros_parameters(controller_name)
    rate = float(fit.covariance_parts["rate_hz"])
    s = fit.leftover_summary
    where = "the calibration logs" if fit.motion_source == "logs" else "a reference motion"
    origin = f" from {source}" if source else ""
    robot = f" (robot {robot_name})" if robot_name else ""
    lines = [
        f"omni_wheel_drive_controller parameters exported by omnical {__version__}{origin}"
        f"{robot}.",
        f"Node {node.key}, type {CONTROLLER_TYPE} (set below): {node.load_hint()}.",
        f"update_rate assumed: {rate:g} Hz (the controller_manager's update_rate, or this "
        f"controller's own): the fit and the covariances are for that period; export again with"
        f" --rate-hz if the controller updates at another rate.",
        "Joints to reverse for this controller (URDF joint axis and hardware interface sign): "
        + (", ".join(fit.reversed_joints) or "none"),
        f"Leftover against the full calibration on {where}: mean final position "
        f"{s['mean_final_position_m']:.4g} m (max {s['max_final_position_m']:.4g} m), mean final "
        f"heading {s['mean_final_heading_deg']:.4g} deg.",
        *(f"warning: {w}" for w in fit.warnings),
    ]
    header = "".join(f"# {comment_text(line)}\n" for line in lines)
    body = yaml.safe_dump(params, sort_keys=False, default_flow_style=None, width=100,
                          allow_unicode=False)
    text = header + body
    parsed = yaml.safe_load(text)
    if parsed != params or list(parsed) != [node.key]:  # pragma: no cover - a bug, not input
        raise AssertionError("the parameter file does not read back as its one node")
    return text
