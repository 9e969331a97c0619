"""Network-safety config, names and remapping (no DDS participant is created here)."""

import pytest

from sim_bridge.bridge import Topics
from sim_bridge.dds import (
    LOOPBACK_XML,
    DdsConfigError,
    check_loopback_config,
    configure_cyclone,
    dds_topic_name,
    domain_id_from_env,
)


def test_default_is_the_shipped_loopback_xml():
    env: dict[str, str] = {}
    desc = configure_cyclone(env)
    assert env["CYCLONEDDS_URI"] == LOOPBACK_XML.as_uri()
    assert "loopback" in desc
    assert LOOPBACK_XML.is_file()
    assert check_loopback_config(env["CYCLONEDDS_URI"]) == []  # all four recipe knobs present


def test_non_loopback_configs_are_refused(tmp_path):
    eth = tmp_path / "eth.xml"
    eth.write_text(
        "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name='eth0'/>"
        "</Interfaces></General></Domain></CycloneDDS>"
    )
    with pytest.raises(DdsConfigError, match="non-loopback"):
        configure_cyclone({"CYCLONEDDS_URI": eth.as_uri()})
    with pytest.raises(DdsConfigError, match="non-loopback"):
        configure_cyclone(
            {
                "CYCLONEDDS_URI": "<General><NetworkInterfaceAddress>10.0.0.3"
                "</NetworkInterfaceAddress></General>"
            }
        )
    none = tmp_path / "none.xml"
    none.write_text(
        "<CycloneDDS><Domain><Tracing><Verbosity>fine</Verbosity></Tracing></Domain></CycloneDDS>"
    )
    with pytest.raises(DdsConfigError, match="no network interface"):
        configure_cyclone({"CYCLONEDDS_URI": str(none)})
    with pytest.raises(DdsConfigError, match="cannot be read"):
        configure_cyclone({"CYCLONEDDS_URI": "file:///nonexistent/cyclone.xml"})


def test_subnet_must_be_asked_for_explicitly(tmp_path):
    eth = tmp_path / "eth.xml"
    eth.write_text(
        "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name='eth0'/>"
        "</Interfaces></General></Domain></CycloneDDS>"
    )
    env = {"CYCLONEDDS_URI": eth.as_uri(), "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert "SUBNET" in configure_cyclone(env)
    assert env["CYCLONEDDS_URI"] == eth.as_uri()  # left alone
    env2 = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    configure_cyclone(env2)
    assert env2["CYCLONEDDS_URI"] == LOOPBACK_XML.as_uri()


def test_user_loopback_config_accepted_with_warnings():
    inline = "<General><Interfaces><NetworkInterface address='127.0.0.1'/></Interfaces></General>"
    warnings = check_loopback_config(inline)
    assert any("Peers" in w for w in warnings)
    assert any("AllowMulticast" in w for w in warnings)
    env = {"CYCLONEDDS_URI": inline}
    assert "user config" in configure_cyclone(env)


def test_domain_id():
    assert domain_id_from_env({}) == 0
    assert domain_id_from_env({"ROS_DOMAIN_ID": "42"}) == 42
    for bad in ("x", "-1", "233"):
        with pytest.raises(DdsConfigError):
            domain_id_from_env({"ROS_DOMAIN_ID": bad})


def test_topic_names_and_remap():
    assert dds_topic_name("/joint_states") == "rt/joint_states"
    assert dds_topic_name("imu/data", "/robot") == "rt/robot/imu/data"
    assert dds_topic_name("/sim/ground_truth") == "rt/sim/ground_truth"
    with pytest.raises(ValueError, match="invalid ROS topic"):
        dds_topic_name("/bad topic")
    t = Topics().remap(["/joint_states:=/robot/joint_states", "imu:=/base_imu"])
    assert t.joint_states == "/robot/joint_states"
    assert t.imu == "/base_imu"
    assert t.joint_commands == "/joint_commands"
    with pytest.raises(ValueError, match="unknown topic"):
        Topics().remap(["/nope:=/x"])
