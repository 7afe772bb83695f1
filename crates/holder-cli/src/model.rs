//! `holder model`: load a URDF the way the controller will and print what the controller would
//! compute from it at one configuration: frames, the tool Jacobian, the mass matrix, gravity
//! and inverse dynamics. This is how a user checks a new URDF before trusting a robot with it.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use holder_model::{LoadOptions, Model, joint_count, load_str};
use nalgebra::{Isometry3, SVector};
use rcm_core::dynamics;
use rcm_core::kinematics::forward;
use serde_json::{Value, json};

/// What to inspect.
#[derive(Clone, Debug)]
pub struct ModelQuery {
    /// Joint positions, rad (m for prismatic joints), in chain order.
    pub q: Vec<f64>,
    /// Joint velocities, rad/s; zeros if absent.
    pub qd: Option<Vec<f64>>,
    /// Joint accelerations, rad/s^2; zeros if absent.
    pub qdd: Option<Vec<f64>>,
}

fn pose_json(p: &Isometry3<f64>) -> Value {
    let r = p.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = p.translation.vector;
    json!({
        "position": [t.x, t.y, t.z],
        "rotation": (0..3).map(|i| (0..3).map(|j| m[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
    })
}

/// Refuse a joint vector of the wrong length or with a non-finite value.
fn check_joint_values(name: &str, v: Option<&Vec<f64>>, n: usize) -> Result<()> {
    if let Some(v) = v {
        if v.len() != n {
            bail!(
                "--{name} has {} values but the chain has {n} joints",
                v.len()
            );
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            bail!("--{name} value {} is not a finite number", i + 1);
        }
    }
    Ok(())
}

fn inspect<const N: usize>(model: &Model<N>, query: &ModelQuery) -> Result<Value> {
    check_joint_values("q", Some(&query.q), N)?;
    check_joint_values("qd", query.qd.as_ref(), N)?;
    check_joint_values("qdd", query.qdd.as_ref(), N)?;
    let to = |v: Option<&Vec<f64>>| {
        v.map_or(SVector::<f64, N>::zeros(), |v| {
            SVector::from_iterator(v.iter().copied())
        })
    };
    let q = to(Some(&query.q));
    let qd = to(query.qd.as_ref());
    let qdd = to(query.qdd.as_ref());
    let chain = &model.chain;
    for (i, j) in chain.joints.iter().enumerate() {
        if q[i] < j.lower || q[i] > j.upper {
            bail!(
                "joint {} ({}) at {} is outside its limits [{}, {}]",
                i + 1,
                model.joint_names[i],
                q[i],
                j.lower,
                j.upper
            );
        }
    }
    let fk = forward(chain, &q);
    let tool = fk.frame(&model.tool.tool);
    let jac = fk.jacobian(&tool.translation.vector);
    let m = dynamics::mass_matrix(chain, &q);
    let g = dynamics::gravity(chain, &q);
    let tau = dynamics::rnea(chain, &q, &qd, &qdd);
    let link_pose = |k: usize| if k == 0 { chain.base } else { fk.links[k - 1] };
    let mut frames = serde_json::Map::new();
    for f in &model.frames {
        frames.insert(f.name.clone(), pose_json(&(link_pose(f.link) * f.pose)));
    }
    let rows = |mat: &dyn Fn(usize, usize) -> f64, r: usize, c: usize| -> Vec<Vec<f64>> {
        (0..r)
            .map(|i| (0..c).map(|j| mat(i, j)).collect())
            .collect()
    };
    let mut out = json!({
        "joints": model.joint_names,
        "tool": pose_json(&tool),
        "frames": frames,
        "jacobian": rows(&|i, j| jac[(i, j)], 6, N),
        "mass_matrix": rows(&|i, j| m[(i, j)], N, N),
        "gravity": g.iter().copied().collect::<Vec<_>>(),
        "rnea": tau.iter().copied().collect::<Vec<_>>(),
        "tip_offset": model.tool.tip_offset,
        "payload_mass": model.tool.payload.mass,
    });
    if model.has_armature() {
        out["armature"] = json!(chain.joints.iter().map(|j| j.armature).collect::<Vec<_>>());
    }
    Ok(out)
}

/// Load `urdf_path` with `opts` and compute the inspection object (see the README for fields).
pub fn model_report(urdf_path: &Path, opts: &LoadOptions, query: &ModelQuery) -> Result<Value> {
    let text = std::fs::read_to_string(urdf_path)
        .with_context(|| format!("cannot read {}", urdf_path.display()))?;
    let n = joint_count(&text, opts).with_context(|| format!("{}", urdf_path.display()))?;
    macro_rules! dispatch {
        ($($k:literal)*) => {
            match n {
                $($k => {
                    let model = load_str::<$k>(&text, opts).with_context(|| format!("{}", urdf_path.display()))?;
                    inspect(&model, query)
                })*
                _ => bail!("{}: {n} moving joints between {} and {}; 1 to 8 are supported", urdf_path.display(), opts.base_link, opts.tool_frame),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8)
}

/// The report as aligned, readable text.
pub fn render_text(v: &Value) -> String {
    let mut s = String::new();
    let num = |x: &Value| format!("{:>10.5}", x.as_f64().unwrap_or(f64::NAN));
    let list = |x: &Value| {
        x.as_array()
            .map(|a| a.iter().map(num).collect::<Vec<_>>().join(" "))
            .unwrap_or_default()
    };
    let joints: Vec<&str> = v["joints"]
        .as_array()
        .map(|a| a.iter().filter_map(|j| j.as_str()).collect())
        .unwrap_or_default();
    let _ = writeln!(s, "joints:       {}", joints.join(", "));
    let pose = |s: &mut String, name: &str, p: &Value| {
        let _ = writeln!(s, "{name:<14}position {} m", list(&p["position"]));
        if let Some(rows) = p["rotation"].as_array() {
            for r in rows {
                let _ = writeln!(s, "{:<14}         {}", "", list(r));
            }
        }
    };
    pose(&mut s, "tool:", &v["tool"]);
    if let Some(frames) = v["frames"].as_object() {
        let _ = writeln!(s, "frames:");
        for (name, p) in frames {
            let _ = writeln!(s, "  {name:<20} {} m", list(&p["position"]));
        }
    }
    let matrix = |s: &mut String, title: &str, m: &Value| {
        let _ = writeln!(s, "{title}");
        if let Some(rows) = m.as_array() {
            for r in rows {
                let _ = writeln!(s, "  {}", list(r));
            }
        }
    };
    matrix(
        &mut s,
        "jacobian at the tool origin (rows vx vy vz wx wy wz; m/rad, 1):",
        &v["jacobian"],
    );
    matrix(
        &mut s,
        "mass matrix (kg m^2, links only):",
        &v["mass_matrix"],
    );
    let _ = writeln!(s, "gravity (N m):   {}", list(&v["gravity"]));
    let _ = writeln!(s, "rnea (N m):      {}", list(&v["rnea"]));
    if !v["armature"].is_null() {
        let _ = writeln!(s, "armature (kg m^2): {}", list(&v["armature"]));
    }
    s
}
