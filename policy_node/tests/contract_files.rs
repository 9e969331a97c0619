//! The contract loader against a good policy folder and each kind of bad one. Every refusal must
//! name the field (or tensor, or file) and the disagreeing values.

use policy_node::core::contract::{
    Contract, ContractError, Policy, MAX_JSON_BYTES, MAX_WEIGHTS_BYTES,
};
use policy_node::test_support::*;
use safetensors::Dtype;
use serde_json::{json, Value};
use std::path::Path;

fn good_tensors() -> Vec<(String, Dtype, Vec<usize>, Vec<u8>)> {
    tensors_of(&synthetic_weights(&synthetic_contract(), 1))
}

/// Write a folder with the given JSON and tensors, load it, return the error text.
fn load_err(
    json: &Value,
    tensors: &[(String, Dtype, Vec<usize>, Vec<u8>)],
) -> (ContractError, String) {
    let dir = tempfile::tempdir().unwrap();
    write_policy_dir(dir.path(), json, &safetensors_bytes(tensors));
    let e = Policy::load(dir.path()).expect_err("must be refused");
    let s = e.to_string();
    (e, s)
}

fn json_err(edit: impl FnOnce(&mut Value)) -> String {
    let mut j = contract_json();
    edit(&mut j);
    load_err(&j, &good_tensors()).1
}

fn assert_has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "error {msg:?} should mention {p:?}");
    }
}

#[test]
fn good_policy_loads() {
    let dir = tempfile::tempdir().unwrap();
    write_synthetic_policy(dir.path(), 3);
    let p = Policy::load(dir.path()).unwrap();
    let c = &p.contract;
    assert_eq!(c.joints.len(), 12);
    assert_eq!(c.joint_names().next(), Some("leg_left_1_joint"));
    assert_eq!(c.observation_size, 45);
    assert_eq!(c.segments.iter().map(|s| s.size).sum::<usize>(), 45);
    assert_eq!(c.control_period_s, 0.02);
    assert_eq!(p.weights.layers.len(), 5);
    assert_eq!(p.weights.layers[4].outputs, 12);
    assert_eq!(c.safety_hints.unwrap().max_tilt_rad, 0.8);
}

#[test]
fn missing_fields_are_named() {
    assert_has(
        &json_err(|j| drop(j.as_object_mut().unwrap().remove("control_period_s"))),
        &["control_period_s"],
    );
    assert_has(
        &json_err(|j| {
            drop(
                j["gait_clock"]
                    .as_object_mut()
                    .unwrap()
                    .remove("single_support_s"),
            )
        }),
        &["gait_clock", "single_support_s"],
    );
    assert_has(
        &json_err(|j| drop(j["joints"][3].as_object_mut().unwrap().remove("upper"))),
        &["joints[3]", "upper"],
    );
    assert_has(
        &json_err(|j| j["network"]["hidden_sizes"] = json!("big")),
        &["network.hidden_sizes"],
    );
}

#[test]
fn wrong_format_or_version() {
    assert_has(
        &json_err(|j| j["format_version"] = json!(2)),
        &["format_version", "version 2"],
    );
    assert_has(
        &json_err(|j| j["format"] = json!("onnx")),
        &["format", "onnx"],
    );
    assert_has(
        &json_err(|j| j["action"]["transform"] = json!("clip")),
        &["action.transform", "clip"],
    );
    assert_has(
        &json_err(|j| j["network"]["activation"] = json!("relu")),
        &["network.activation", "relu"],
    );
}

#[test]
fn inconsistent_sizes() {
    assert_has(
        &json_err(|j| j["observation"]["size"] = json!(46)),
        &["observation.size", "46", "45"],
    );
    assert_has(
        &json_err(|j| j["network"]["input_size"] = json!(48)),
        &["network.input_size", "48"],
    );
    assert_has(
        &json_err(|j| j["network"]["output_size"] = json!(24)),
        &["network.output_size", "24"],
    );
    assert_has(
        &json_err(|j| j["action"]["size"] = json!(13)),
        &["action.size", "13"],
    );
    assert_has(
        &json_err(|j| j["observation"]["segments"][4]["size"] = json!(11)),
        &["segments[4] (joint_vel).size", "expected 12", "11"],
    );
    assert_has(
        &json_err(|j| j["observation"]["segments"][2]["scale"] = json!([2.0, 2.0])),
        &["segments[2] (command).scale", "length 2"],
    );
    assert_has(
        &json_err(|j| j["observation"]["segments"][2]["scale"] = json!([2.0, 2.0, 0.5])),
        &["command", "disagrees", "commands.scale"],
    );
    assert_has(
        &json_err(|j| j["observation"]["segments"][6]["name"] = json!("phase")),
        &["unknown segment", "phase"],
    );
    assert_has(
        &json_err(|j| {
            drop(
                j["observation"]["segments"]
                    .as_array_mut()
                    .unwrap()
                    .remove(0),
            )
        }),
        &["observation"],
    );
    assert_has(
        &json_err(|j| j["network"]["layers"] = json!(["a", "b"])),
        &["network.layers", "2 layer names"],
    );
    assert_has(
        &json_err(|j| j["gait_clock"]["cycle_s"] = json!(1.1)),
        &["gait_clock.cycle_s", "1.1"],
    );
    assert_has(
        &json_err(|j| j["commands"]["lower"] = json!([0.1, -0.3, -0.5])),
        &["commands", "contain 0"],
    );
    assert_has(
        &json_err(|j| j["commands"]["upper"] = json!([1.0, 0.3])),
        &["commands.upper", "3 values"],
    );
}

#[test]
fn joint_errors() {
    assert_has(
        &json_err(|j| j["joints"][7]["name"] = json!("leg_left_2_joint")),
        &["joints[7].name", "duplicate", "leg_left_2_joint"],
    );
    assert_has(
        &json_err(|j| {
            j["joints"][2]["lower"] = json!(1.0);
            j["joints"][2]["upper"] = json!(0.5);
        }),
        &["joints[2] (leg_left_3_joint).lower", "1", "0.5"],
    );
    assert_has(
        &json_err(|j| j["joints"][3]["default"] = json!(3.0)),
        &["joints[3] (leg_left_4_joint).default", "3"],
    );
    assert_has(
        &json_err(|j| j["joints"][0]["action_scale"] = json!(0.0)),
        &["action_scale", "> 0"],
    );
    // JSON has no NaN literal; a huge number overflowing to inf is the reachable non-finite case
    let text = contract_json()
        .to_string()
        .replacen("\"kp\":1000.0", "\"kp\":1e999", 1);
    let e = Contract::from_json(&text, Path::new("x.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("kp") || e.contains("x.json"), "{e}");
}

#[test]
fn joint_set_mismatch_against_robot() {
    let c = synthetic_contract();
    let names = leg_joint_names();
    let refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
    c.check_joint_set(refs.iter().copied()).unwrap();
    // reordering is fine: the set matters
    c.check_joint_set(refs.iter().rev().copied()).unwrap();
    let mut robot = refs.clone();
    robot[11] = "leg_right_7_joint";
    let e = c.check_joint_set(robot.iter().copied()).unwrap_err();
    match &e {
        ContractError::JointSet {
            missing,
            unexpected,
        } => {
            assert_eq!(missing, &["leg_right_7_joint"]);
            assert_eq!(unexpected, &["leg_right_6_joint"]);
        }
        other => panic!("{other}"),
    }
    assert_has(&e.to_string(), &["leg_right_7_joint", "leg_right_6_joint"]);
}

#[test]
fn mjcf_hash_checked_when_model_at_hand() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("reemc.xml");
    std::fs::write(&model, b"<mujoco/>").unwrap();
    let mut j = contract_json();
    // sha256("<mujoco/>")
    let digest = "b2b7c9f2a5f0b0f0f7f4b0a0e6f4c1b8f1f5d0e7a3e5f0d3b6a1c2e4f5a6b7c8";
    j["mjcf"]["sha256"] = json!(digest);
    let c = Contract::from_json(&j.to_string(), Path::new("p.json")).unwrap();
    let e = c.check_mjcf(&model).unwrap_err().to_string();
    assert_has(&e, &["MJCF hash mismatch", digest, "reemc.xml"]);
    // The right digest passes: compute it through the error message of the wrong one.
    let actual = e.rsplit(' ').next().unwrap().to_string();
    j["mjcf"]["sha256"] = json!(actual);
    let c = Contract::from_json(&j.to_string(), Path::new("p.json")).unwrap();
    c.check_mjcf(&model).unwrap();
    assert!(c.check_mjcf(&dir.path().join("absent.xml")).is_err());
    assert_has(
        &json_err(|j| j["mjcf"]["sha256"] = json!("abc")),
        &["mjcf.sha256", "abc"],
    );
}

#[test]
fn wrong_tensor_shapes_dtypes_and_missing_tensors() {
    let j = contract_json();
    let mut t = good_tensors();
    let i = t.iter().position(|x| x.0 == "hidden_2.kernel").unwrap();
    t[i].2 = vec![64, 256];
    assert_has(
        &load_err(&j, &t).1,
        &["hidden_2.kernel", "[64, 256]", "[128, 128]"],
    );

    let mut t = good_tensors();
    t.retain(|x| x.0 != "hidden_4.bias");
    assert_has(&load_err(&j, &t).1, &["hidden_4.bias", "missing"]);

    let mut t = good_tensors();
    let i = t.iter().position(|x| x.0 == "obs_mean").unwrap();
    t[i].1 = Dtype::I32;
    assert_has(&load_err(&j, &t).1, &["obs_mean", "I32", "F32"]);

    let mut t = good_tensors();
    let i = t.iter().position(|x| x.0 == "obs_std").unwrap();
    t[i].1 = Dtype::F16;
    t[i].3.truncate(90);
    assert_has(&load_err(&j, &t).1, &["obs_std", "F16"]);
}

#[test]
fn nan_or_inf_weights_and_bad_std() {
    let j = contract_json();
    for (name, at, value) in [
        ("hidden_1.kernel", 777usize, f32::NAN),
        ("hidden_0.bias", 5, f32::INFINITY),
        ("obs_mean", 44, f32::NEG_INFINITY),
    ] {
        let mut t = good_tensors();
        let i = t.iter().position(|x| x.0 == name).unwrap();
        t[i].3[at * 4..at * 4 + 4].copy_from_slice(&value.to_le_bytes());
        assert_has(
            &load_err(&j, &t).1,
            &[name, &format!("element {at}"), "not finite"],
        );
    }
    let mut t = good_tensors();
    let i = t.iter().position(|x| x.0 == "obs_std").unwrap();
    t[i].3[8..12].copy_from_slice(&0.0f32.to_le_bytes());
    assert_has(&load_err(&j, &t).1, &["obs_std", "element 2", "> 0"]);
}

#[test]
fn corrupt_safetensors() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = safetensors_bytes(&good_tensors());
    write_policy_dir(dir.path(), &contract_json(), &bytes[..bytes.len() / 2]);
    let e = Policy::load(dir.path()).unwrap_err().to_string();
    assert_has(&e, &["policy.safetensors", "not a valid safetensors"]);
    // a header length pointing past the end
    bytes[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    write_policy_dir(dir.path(), &contract_json(), &bytes);
    assert_has(
        &Policy::load(dir.path()).unwrap_err().to_string(),
        &["not a valid safetensors"],
    );
    // garbage
    write_policy_dir(dir.path(), &contract_json(), b"hello");
    assert!(Policy::load(dir.path()).is_err());
    // empty
    write_policy_dir(dir.path(), &contract_json(), b"");
    assert!(Policy::load(dir.path()).is_err());
}

#[test]
fn missing_files() {
    let dir = tempfile::tempdir().unwrap();
    let e = Policy::load(dir.path()).unwrap_err();
    assert!(matches!(e, ContractError::Io { .. }));
    assert_has(&e.to_string(), &["policy.json"]);
    std::fs::write(dir.path().join("policy.json"), contract_json().to_string()).unwrap();
    assert_has(
        &Policy::load(dir.path()).unwrap_err().to_string(),
        &["policy.safetensors"],
    );
}

#[test]
fn oversized_and_non_utf8_files() {
    let dir = tempfile::tempdir().unwrap();
    write_synthetic_policy(dir.path(), 1);
    let big = vec![b' '; MAX_JSON_BYTES as usize + 1];
    std::fs::write(dir.path().join("policy.json"), &big).unwrap();
    let e = Policy::load(dir.path()).unwrap_err();
    assert!(matches!(e, ContractError::TooLarge { .. }), "{e}");
    assert_has(
        &e.to_string(),
        &["policy.json", &(MAX_JSON_BYTES + 1).to_string()],
    );

    write_synthetic_policy(dir.path(), 1);
    let f = std::fs::File::options()
        .append(true)
        .open(dir.path().join("policy.safetensors"))
        .unwrap();
    f.set_len(MAX_WEIGHTS_BYTES + 1).unwrap();
    let e = Policy::load(dir.path()).unwrap_err();
    assert!(matches!(e, ContractError::TooLarge { .. }), "{e}");

    write_synthetic_policy(dir.path(), 1);
    std::fs::write(dir.path().join("policy.json"), [0xff, 0xfe, b'{']).unwrap();
    assert_has(
        &Policy::load(dir.path()).unwrap_err().to_string(),
        &["UTF-8"],
    );
    std::fs::write(dir.path().join("policy.json"), b"{\"format\": ").unwrap();
    assert!(matches!(
        Policy::load(dir.path()).unwrap_err(),
        ContractError::Json { .. }
    ));
}
