//! `holder model` run as a user runs it: the real binary on the shipped URDF.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn urdf(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name)
}

fn holder(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_holder"))
        .args(args)
        .output()
        .expect("holder runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn report(q: &[f64]) -> Value {
    let q: Vec<String> = q.iter().map(|x| format!("{x}")).collect();
    let path = urdf("ra605_710.urdf");
    let (ok, out, err) = holder(&[
        "model",
        path.to_str().unwrap(),
        "--q",
        &q.join(","),
        "--json",
    ]);
    assert!(ok, "holder model failed: {err}");
    serde_json::from_str(&out).expect("one JSON object")
}

fn position(v: &Value) -> [f64; 3] {
    let p = v["tool"]["position"].as_array().unwrap();
    [0, 1, 2].map(|i| p[i].as_f64().unwrap())
}

#[test]
fn json_has_every_documented_field_with_the_right_shapes() {
    let v = report(&[0.1, 0.35, 0.45, 0.15, -1.1, 0.2]);
    assert_eq!(v["joints"].as_array().unwrap().len(), 6);
    assert_eq!(v["tool"]["rotation"].as_array().unwrap().len(), 3);
    assert_eq!(v["jacobian"].as_array().unwrap().len(), 6);
    assert!(
        v["jacobian"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r.as_array().unwrap().len() == 6)
    );
    assert_eq!(v["mass_matrix"].as_array().unwrap().len(), 6);
    assert_eq!(v["gravity"].as_array().unwrap().len(), 6);
    assert_eq!(v["rnea"].as_array().unwrap().len(), 6);
    assert_eq!(v["armature"].as_array().unwrap().len(), 6);
    for name in [
        "base_link",
        "link_6",
        "ft_sensor",
        "tool",
        "scope_tip",
        "view",
    ] {
        assert!(
            v["frames"][name]["position"].is_array(),
            "frame {name} listed"
        );
    }
    // At rest, inverse dynamics is gravity (two code paths: equal to rounding).
    for i in 0..6 {
        let (r, g) = (
            v["rnea"][i].as_f64().unwrap(),
            v["gravity"][i].as_f64().unwrap(),
        );
        assert!(
            (r - g).abs() < 1e-12 * (1.0 + g.abs()),
            "joint {i}: rnea {r}, gravity {g}"
        );
    }
}

#[test]
fn the_printed_jacobian_moves_the_printed_tool_position() {
    let q = [0.1, 0.35, 0.45, 0.15, -1.1, 0.2];
    let base = report(&q);
    let p0 = position(&base);
    let h = 1e-6;
    for i in 0..6 {
        let mut qp = q;
        qp[i] += h;
        let p1 = position(&report(&qp));
        for k in 0..3 {
            let fd = (p1[k] - p0[k]) / h;
            let j = base["jacobian"][k][i].as_f64().unwrap();
            assert!(
                (fd - j).abs() < 1e-5,
                "J[{k}][{i}] = {j}, finite difference {fd}"
            );
        }
    }
}

#[test]
fn flange_at_the_zero_pose_is_where_the_reference_puts_it() {
    let v = report(&[0.0; 6]);
    let p = v["frames"]["link_6"]["position"].as_array().unwrap();
    let expected = [0.0, 0.4545, 0.755];
    for k in 0..3 {
        assert!((p[k].as_f64().unwrap() - expected[k]).abs() < 1e-9);
    }
}

#[test]
fn bad_arguments_get_clear_errors() {
    let path = urdf("ra605_710.urdf");
    let (ok, _, err) = holder(&["model", path.to_str().unwrap(), "--q", "0,0,0"]);
    assert!(!ok);
    assert!(
        err.contains("--q has 3 values but the chain has 6 joints"),
        "{err}"
    );
    let (ok, _, err) = holder(&["model", path.to_str().unwrap(), "--q", "0,5,0,0,0,0"]);
    assert!(!ok);
    assert!(
        err.contains("joint 2 (joint_2)") && err.contains("outside its limits"),
        "{err}"
    );
    let (ok, _, err) = holder(&[
        "model",
        path.to_str().unwrap(),
        "--q",
        "0,0,0,0,0,0",
        "--tool",
        "no_such_link",
    ]);
    assert!(!ok);
    assert!(err.contains("no_such_link"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("broken.urdf");
    std::fs::write(&broken, "<robot name=\"x\"><link name=\"a\"/>").unwrap();
    let (ok, _, err) = holder(&["model", broken.to_str().unwrap(), "--q", "0"]);
    assert!(!ok);
    assert!(err.contains("broken.urdf"), "{err}");
}

#[test]
fn seven_joint_model_dispatches_at_run_time() {
    let path = urdf("arm7.urdf");
    let (ok, out, err) = holder(&[
        "model",
        path.to_str().unwrap(),
        "--q",
        "0.1,0.5,0.1,-1.2,0.2,0.8,0.3",
        "--json",
    ]);
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["joints"].as_array().unwrap().len(), 7);
    assert_eq!(v["mass_matrix"][6].as_array().unwrap().len(), 7);
}
