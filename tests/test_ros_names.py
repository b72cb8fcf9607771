"""ROS 2 names: rmw's rules, parameter-file node keys and comment sanitizing (calib.ros_names).

The node-name and namespace tables start with the cases of rmw's own tests (ros2/rmw 33118c9,
``rmw/test/test_validate_node_name.cpp`` and ``test_validate_namespace.cpp``), then add the
hostile names of issue 18;
the lookup in :func:`cm_lookup` transcribes ``get_parameter_from_param_files`` of
ros-controls/ros2_control 53b9999 (``controller_manager/controller_manager_services.py``),
which ``ros2 control load_controller`` and the spawner use to read ``type`` from a file.
"""

from __future__ import annotations

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from calib.errors import InputError
from calib.ros_names import (
    NAMESPACE_MAX_LENGTH,
    NODE_NAME_MAX_LENGTH,
    check_joint_name,
    comment_text,
    namespace_problem,
    node_key,
    node_name_problem,
)


def cm_lookup(parameters: dict, controller_name: str, namespace: str, name: str) -> object:
    """``get_parameter_from_param_files`` for one parsed file (None when not found)."""
    namespaced = f"/{controller_name}" if namespace == "/" else f"{namespace}/{controller_name}"
    wildcard, ros = "/**", "ros__parameters"
    found = None
    for key in [controller_name, namespaced, f"{wildcard}/{controller_name}",
                f"{wildcard}{namespaced}"]:
        if key in parameters:
            if key == controller_name and namespace != "/":
                break  # "Missing namespace ... or wildcard in parameter file"
            found = parameters[key]
        elif wildcard in parameters and key in parameters[wildcard]:
            found = parameters[wildcard][key]
        elif wildcard in parameters and ros in parameters[wildcard]:
            found = parameters[wildcard]
        if found and ros in found and name in found[ros]:
            break
    if found and name in found[ros]:
        return found[ros][name]
    return None


@pytest.mark.parametrize(("name", "problem"), [
    # rmw's test_validate_node_name.cpp
    ("nodename", None), ("node_name", None), ("", "must not be empty"),
    ("node/name", "other than alphanumerics"), ("node_{name}", "other than alphanumerics"),
    ("~node_name", "other than alphanumerics"), ("with spaces", "other than alphanumerics"),
    ("with.periods", "other than alphanumerics"), ("42node", "must not start with a number"),
    # the hostile names of issue 18
    ("my_node_name", None), ("MyNode1", None), ("_private", None), ("a" * 255, None),
    ("", "must not be empty"), ("1abc", "must not start with a number"),
    ("&anc", "other than alphanumerics"), ("a\tb", "other than alphanumerics"),
    ("a\nb", "other than alphanumerics"), ("my-node", "other than alphanumerics"),
    ("ns/node", "other than alphanumerics"), ("nöde", "other than alphanumerics"),
    ("a" * 256, "should not exceed '255'"),
])
def test_node_name_rules(name, problem):
    why = node_name_problem(name)
    assert (why is None) if problem is None else (problem in why)


@pytest.mark.parametrize(("ns", "problem"), [
    # rmw's test_validate_namespace.cpp
    ("/", None), ("/basename_only", None), ("/with_one/heirarchy", None),
    ("not_absolute", "must be absolute"), ("not/absolute", "must be absolute"),
    ("/ends/with/", "must not end"), ("/~/unexpanded_tilde", "other than"),
    ("/unexpanded_sub/{node}", "other than"), ("/question?", "other than"),
    ("/with spaces", "other than"), ("/repeated//slashes", "repeated '/'"),
    ("/9starts_with_number", "starts with a number"),
    # more
    ("/", None), ("/robot1", None), ("/a/b_c/d", None), ("/" + "a" * (NAMESPACE_MAX_LENGTH - 1),
                                                         None),
    ("", "must not be empty"), ("robot1", "must be absolute"), ("/robot1/", "must not end"),
    ("/a//b", "repeated '/'"), ("/1robot", "starts with a number"), ("/a b", "other than"),
    ("/" + "a" * NAMESPACE_MAX_LENGTH, "should not exceed"),
])
def test_namespace_rules(ns, problem):
    why = namespace_problem(ns)
    assert (why is None) if problem is None else (problem in why)


@pytest.mark.parametrize(("spec", "key", "name", "namespace"), [
    ("omni_wheel_drive_controller", "omni_wheel_drive_controller", "omni_wheel_drive_controller",
     None),
    ("/omni", "/omni", "omni", "/"),
    ("/robot1/omni_controller", "/robot1/omni_controller", "omni_controller", "/robot1"),
    ("robot1/omni_controller", "/robot1/omni_controller", "omni_controller", "/robot1"),
    ("/fleet/robot1/omni", "/fleet/robot1/omni", "omni", "/fleet/robot1"),
    ("/**/omni", "/**/omni", "omni", "/**"),
    ("/**/robot1/omni", "/**/robot1/omni", "omni", "/**/robot1"),
])
def test_node_keys(spec, key, name, namespace):
    k = node_key(spec)
    assert (k.key, k.name, k.namespace) == (key, name, namespace)


@pytest.mark.parametrize(("spec", "message"), [
    ("1abc", "must not start with a number"), ("&anc", "other than alphanumerics"),
    ("a\tb", "other than alphanumerics"), ("a\nb", "other than alphanumerics"),
    ("a" * 300, "should not exceed '255'"), ("", "must not be empty"),
    ("/robot1/", "must not be empty"), ("//omni", "repeated '/'"), ("/r1//omni", "repeated"),
    ("/1r/omni", "starts with a number"), ("/**", "other than alphanumerics"),
    ("/**omni", "other than alphanumerics"), ("/a b/omni", "other than"),
])
def test_bad_controller_names_are_refused_in_one_line(spec, message):
    with pytest.raises(InputError, match="is not a ROS 2 node name") as info:
        node_key(spec)
    text = str(info.value)
    assert message in text
    assert "\n" not in text and "\t" not in text and len(text) < 200


@pytest.mark.parametrize(("spec", "namespace"), [
    ("omni", "/"), ("/omni", "/"), ("/robot1/omni", "/robot1"), ("robot1/omni", "/robot1"),
    ("/**/omni", "/robot7"), ("/**/omni", "/"), ("/**/robot1/omni", "/robot1"),
])
def test_controller_manager_finds_the_type_under_the_key(spec, namespace):
    k = node_key(spec)
    doc = yaml.safe_load(yaml.safe_dump({k.key: {"ros__parameters": {"type": "T"}}}))
    assert cm_lookup(doc, k.name, namespace, "type") == "T"


def test_a_namespaced_key_is_not_found_from_another_namespace():
    """The transcription can fail: a file for /robot1 is not read for /robot2."""
    k = node_key("/robot1/omni")
    doc = {k.key: {"ros__parameters": {"type": "T"}}}
    assert cm_lookup(doc, "omni", "/robot2", "type") is None
    assert cm_lookup({"omni": {"ros__parameters": {"type": "T"}}}, "omni", "/robot1",
                     "type") is None


@pytest.mark.parametrize("name", ["wheel_1", "front_left_wheel_joint", "robot1/wheel_1", "_w"])
def test_joint_names_accepted(name):
    check_joint_name(name)


@pytest.mark.parametrize("name", ["1abc", "&anc", "a\tb", "a\nb", "a" * 300, "", "/w", "w/",
                                  "a//b", "wheel 1", "wheel-1", "w: 1", "w\u2028x"])
def test_joint_names_refused(name):
    with pytest.raises(InputError, match="is not a ROS name") as info:
        check_joint_name(name)
    assert "\n" not in str(info.value) and "\u2028" not in str(info.value)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_a_comment_cannot_end(text):
    """Whatever the text, ``# `` + comment_text is one YAML comment: it parses as nothing."""
    line = "# " + comment_text(text)
    assert line.splitlines() == [line]
    assert yaml.safe_load(line + "\n") is None
    assert yaml.safe_load(line + "\nkey: 1\n") == {"key": 1}


def test_comment_text_escapes_every_yaml_line_break():
    for brk in ("\n", "\r", "\r\n", "\x85", "\u2028", "\u2029", "\t", "\x00", "\ufeff"):
        text = comment_text(f"a{brk}evil: 1")
        assert text.isprintable() and text.startswith("a\\"), text
    assert comment_text("robot Ü 1") == "robot Ü 1"


def test_limits_are_rmws():
    assert NODE_NAME_MAX_LENGTH == 255  # RMW_NODE_NAME_MAX_NAME_LENGTH
    assert NAMESPACE_MAX_LENGTH == 245  # RMW_TOPIC_MAX_NAME_LENGTH (255 - 8) - 2
