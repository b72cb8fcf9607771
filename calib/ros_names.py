"""ROS 2 names and parameter-file node keys, checked by ROS's own rules.

The rules are those of ``rmw`` (ros2/rmw, ``rmw/src/validate_node_name.c`` and
``rmw/src/validate_namespace.c``, via ``validate_full_topic_name.c``):

- a node name is non-empty, holds only ``[A-Za-z0-9_]``, does not start with a digit and has at
  most :data:`NODE_NAME_MAX_LENGTH` (``RMW_NODE_NAME_MAX_NAME_LENGTH``) characters;
- a namespace is ``/`` or ``/``-separated tokens of the same characters, absolute (leading
  ``/``), without a trailing or repeated ``/``, no token starting with a digit, at most
  :data:`NAMESPACE_MAX_LENGTH` (``RMW_NAMESPACE_MAX_LENGTH`` = 255 - 8 - 2) characters.

A ROS 2 parameter file addresses a node by a top-level key above ``ros__parameters``
(``rcl_yaml_param_parser/src/parse.c``, ``_validate_name``): the node name, a fully qualified
``/namespace/name``, or a wildcard ``/**`` namespace. ``controller_manager``'s spawner and
``ros2 control load_controller`` look a controller up only under the flat keys ``name``,
``/namespace/name``, ``/**/name`` and ``/**/namespace/name``
(ros-controls/ros2_control, ``controller_manager/controller_manager_services.py``,
``get_parameter_from_param_files``), never in nested mappings, so a namespaced controller is
written under its flat fully qualified key.

Joint names (the controller's ``wheel_names``) have no rule of their own in ROS; the export
holds them to a relative ROS name: node-name tokens joined by single ``/``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from calib.errors import InputError

__all__ = [
    "NAMESPACE_MAX_LENGTH",
    "NODE_NAME_MAX_LENGTH",
    "WILDCARD_NAMESPACE",
    "NodeKey",
    "check_joint_name",
    "comment_text",
    "namespace_problem",
    "node_key",
    "node_name_problem",
]

#: ``RMW_NODE_NAME_MAX_NAME_LENGTH``.
NODE_NAME_MAX_LENGTH = 255
#: ``RMW_NAMESPACE_MAX_LENGTH``: ``RMW_TOPIC_MAX_NAME_LENGTH`` (255 - 8 reserved) minus 2.
NAMESPACE_MAX_LENGTH = 255 - 8 - 2
#: The parameter-file namespace that matches every namespace.
WILDCARD_NAMESPACE = "/**"

_TOKEN_CHARS = re.compile(r"[A-Za-z0-9_]*")


def node_name_problem(name: str) -> str | None:
    """Why ``name`` is not a ROS 2 node name (``rmw_validate_node_name``), or None.

    Parameters
    ----------
    name : str

    Returns
    -------
    str or None
        rmw's own wording of the first rule broken.
    """
    if not name:
        return "node name must not be empty"
    if not _TOKEN_CHARS.fullmatch(name):
        return "node name must not contain characters other than alphanumerics or '_'"
    if name[0].isdigit():
        return "node name must not start with a number"
    if len(name) > NODE_NAME_MAX_LENGTH:
        return f"node name length should not exceed '{NODE_NAME_MAX_LENGTH}'"
    return None


def namespace_problem(namespace: str) -> str | None:
    """Why ``namespace`` is not a ROS 2 namespace (``rmw_validate_namespace``), or None.

    Parameters
    ----------
    namespace : str
        Absolute: ``/`` or ``/a/b``.

    Returns
    -------
    str or None
        rmw's own wording of the first rule broken.
    """
    if namespace == "/":
        return None
    if not namespace:
        return "namespace must not be empty"
    if not namespace.startswith("/"):
        return "namespace must be absolute, it must lead with a '/'"
    if namespace.endswith("/"):
        return "namespace must not end with a '/', unless only a '/'"
    if not re.fullmatch(r"[A-Za-z0-9_/]*", namespace):
        return "namespace must not contain characters other than alphanumerics, '_', or '/'"
    tokens = namespace[1:].split("/")
    if any(not t for t in tokens):
        return "namespace must not contain repeated '/'"
    if any(t[0].isdigit() for t in tokens):
        return "namespace must not have a token that starts with a number"
    if len(namespace) > NAMESPACE_MAX_LENGTH:
        return f"namespace should not exceed '{NAMESPACE_MAX_LENGTH}'"
    return None


@dataclass(frozen=True)
class NodeKey:
    """A node as a parameter file addresses it.

    Attributes
    ----------
    name : str
        The node (controller) name, as ``ros2 control load_controller`` takes it.
    namespace : str or None
        Absolute namespace (``/robot1``, or :data:`WILDCARD_NAMESPACE`, or ``/**/robot1``);
        None for a bare name, which matches the node in the root namespace.
    """

    name: str
    namespace: str | None = None

    @property
    def key(self) -> str:
        """The top-level key of the parameter file (``name`` or ``namespace/name``)."""
        if self.namespace is None:
            return self.name
        return f"{self.namespace.rstrip('/')}/{self.name}"

    def load_hint(self) -> str:
        """How ``controller_manager``'s tools find this key, in words (one line)."""
        if self.namespace is None or self.namespace == "/":
            return (f"ros2 control load_controller {self.name} PARAMS.yaml (or the spawner) "
                    "finds it in the root namespace")
        if self.namespace.startswith(WILDCARD_NAMESPACE):
            return (f"ros2 control load_controller {self.name} PARAMS.yaml (or the spawner) "
                    "finds it in any namespace")
        return (f"ros2 control load_controller {self.name} PARAMS.yaml (or the spawner) finds it "
                f"when run in the namespace {self.namespace} (--ros-args -r "
                f"__ns:={self.namespace})")


def node_key(spec: str) -> NodeKey:
    """Parse a controller name: ``name``, ``/name``, ``ns/name``, ``/ns/name`` or ``/**/name``.

    A relative namespace is made absolute (``robot1/c`` -> ``/robot1/c``), as
    ``rcl_yaml_param_parser`` does, so that ``controller_manager``'s tools find the key.

    Parameters
    ----------
    spec : str

    Returns
    -------
    NodeKey

    Raises
    ------
    InputError
        If the node name or the namespace breaks ROS's rules; the message names the rule.
    """
    wildcard = spec.startswith(WILDCARD_NAMESPACE + "/")
    rest = spec[len(WILDCARD_NAMESPACE):] if wildcard else spec
    namespace, slash, name = rest.rpartition("/")
    why = node_name_problem(name)
    if why is None and slash:
        # The whole path obeys the namespace rules (tokens, no repeated '/'), then its head.
        path = rest if rest.startswith("/") else "/" + rest
        namespace = path[: path.rindex("/")] or "/"
        why = ("namespace must not contain repeated '/'" if "//" in path
               else namespace_problem(namespace))
    if why is not None:
        raise InputError(f"controller name {_shown(spec)} is not a ROS 2 node name: {why}")
    if not slash:
        return NodeKey(name)
    if wildcard:
        return NodeKey(name, WILDCARD_NAMESPACE + ("" if namespace == "/" else namespace))
    return NodeKey(name, namespace)


def check_joint_name(name: str, what: str = "wheel name") -> None:
    """Raise unless ``name`` is a relative ROS name: node-name tokens joined by single ``/``.

    Parameters
    ----------
    name : str
    what : str
        What the name is, for the message.

    Raises
    ------
    InputError
        Naming the name (quoted, control characters escaped) and the rule it breaks.
    """
    why = None
    if len(name) > NODE_NAME_MAX_LENGTH:
        why = f"longer than {NODE_NAME_MAX_LENGTH} characters"
    else:
        for token in name.split("/"):
            why = node_name_problem(token)
            if why is not None:
                why = why.replace("node name", "each '/'-separated part" if "/" in name
                                  else "a ROS name")
                break
    if why is not None:
        raise InputError(f"{what} {_shown(name)} is not a ROS name: {why}")


def _shown(name: str, at_most: int = 60) -> str:
    """``repr(name)`` (control characters escaped), clipped to about ``at_most`` characters."""
    return repr(name) if len(name) <= at_most else repr(name[: at_most - 3]) + "..."


def comment_text(text: str) -> str:
    """``text`` made safe for one YAML comment line: every non-printable character escaped.

    Line breaks (``\\n``, ``\\r``, and YAML's ``\\x85``, ``\\u2028``, ``\\u2029``), tabs, other
    control and format characters become Python escapes (``\\n``, ``\\x85`` ...), so nothing in
    a comment can end it and start a YAML node.

    Parameters
    ----------
    text : str

    Returns
    -------
    str
        Printable characters only.
    """
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii")
                   for ch in text)
