//! The main signals of a replay, one row per step, and their CSV export.
//!
//! Columns (SI units):
//! - `time_s`: log time (s); `state`: the controller state after the step;
//! - `q1..qN`: measured joint positions (rad);
//! - `cmd_mode`, `cmd1..cmdN`: the command (rad in position mode, N m in torque mode, empty for
//!   hold and brake);
//! - `fs_x..ts_z`: the raw sensor wrench in the sensor frame (N, N m);
//! - `fw_x..tw_z`: the external wrench in world axes (N, N m; moments about the trocar, or about
//!   the tool origin in translate);
//! - `tool_x..tool_z`: the tool origin in world (m);
//! - `zxz_a..zxz_c`: the tool orientation as the paper's ZXZ angles A, B, C (rad);
//! - `rcm_error_m` (m), `trocar_force_n` (N);
//! - with a what-if, `whatif_mode` and `whatif1..whatifN`: the changed controller's command.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::ReplayError;

/// One step's signals.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Log time, s.
    pub time_s: f64,
    /// The controller state's name after the step.
    pub state: &'static str,
    /// Measured joint positions, rad.
    pub q: Vec<f64>,
    /// The command's mode name.
    pub cmd_mode: &'static str,
    /// The command's values (empty for hold and brake).
    pub cmd: Vec<f64>,
    /// Raw sensor force and moment, sensor frame, N and N m.
    pub wrench_sensor: [f64; 6],
    /// External force and moment, world axes, moments about the trocar, N and N m.
    pub wrench_world: [f64; 6],
    /// Tool origin, world, m.
    pub tool_position: [f64; 3],
    /// ZXZ angles A, B, C of the tool, rad.
    pub zxz: [f64; 3],
    /// RCM error |e|, m.
    pub rcm_error: f64,
    /// Estimated trocar force, N.
    pub trocar_force: f64,
    /// The changed controller's command mode and values, with a what-if.
    pub what_if: Option<(&'static str, Vec<f64>)>,
}

/// The rows of a replay.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Signals {
    /// Joints per row.
    pub joints: usize,
    /// The rows, in step order.
    pub rows: Vec<Row>,
}

impl Signals {
    /// The CSV header line's fields.
    pub fn header(&self, with_what_if: bool) -> Vec<String> {
        let n = self.joints;
        let mut h = vec!["time_s".to_string(), "state".to_string()];
        h.extend((1..=n).map(|i| format!("q{i}")));
        h.push("cmd_mode".into());
        h.extend((1..=n).map(|i| format!("cmd{i}")));
        for name in [
            "fs_x",
            "fs_y",
            "fs_z",
            "ts_x",
            "ts_y",
            "ts_z",
            "fw_x",
            "fw_y",
            "fw_z",
            "tw_x",
            "tw_y",
            "tw_z",
            "tool_x",
            "tool_y",
            "tool_z",
            "zxz_a",
            "zxz_b",
            "zxz_c",
            "rcm_error_m",
            "trocar_force_n",
        ] {
            h.push(name.into());
        }
        if with_what_if {
            h.push("whatif_mode".into());
            h.extend((1..=n).map(|i| format!("whatif{i}")));
        }
        h
    }

    /// Writes `signals.csv` into `dir` (created if needed) and returns its path. Floats are
    /// written in Rust's shortest round-trip form, so the CSV holds the exact values.
    pub fn write_csv(&self, dir: &Path) -> Result<PathBuf, ReplayError> {
        std::fs::create_dir_all(dir).map_err(|e| ReplayError::io(dir, e))?;
        let path = dir.join("signals.csv");
        let file = std::fs::File::create(&path).map_err(|e| ReplayError::io(&path, e))?;
        let mut w = std::io::BufWriter::new(file);
        let with_what_if = self.rows.iter().any(|r| r.what_if.is_some());
        let io = |e| ReplayError::io(&path, e);
        writeln!(w, "{}", self.header(with_what_if).join(",")).map_err(io)?;
        let mut line = String::new();
        for r in &self.rows {
            line.clear();
            push_values(&mut line, &[r.time_s]);
            line.push(',');
            line.push_str(r.state);
            line.push(',');
            push_values(&mut line, &r.q);
            line.push(',');
            line.push_str(r.cmd_mode);
            line.push(',');
            push_padded(&mut line, &r.cmd, self.joints);
            line.push(',');
            push_values(&mut line, &r.wrench_sensor);
            line.push(',');
            push_values(&mut line, &r.wrench_world);
            line.push(',');
            push_values(&mut line, &r.tool_position);
            line.push(',');
            push_values(&mut line, &r.zxz);
            line.push(',');
            push_values(&mut line, &[r.rcm_error, r.trocar_force]);
            if with_what_if {
                line.push(',');
                match &r.what_if {
                    Some((mode, v)) => {
                        line.push_str(mode);
                        line.push(',');
                        push_padded(&mut line, v, self.joints);
                    }
                    None => {
                        line.push(',');
                        push_padded(&mut line, &[], self.joints);
                    }
                }
            }
            writeln!(w, "{line}").map_err(io)?;
        }
        w.flush().map_err(io)?;
        Ok(path)
    }
}

fn push_values(line: &mut String, values: &[f64]) {
    use std::fmt::Write as _;
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            line.push(',');
        }
        let _ = write!(line, "{v:?}");
    }
}

/// `n` fields: the values, then empty fields for the missing ones.
fn push_padded(line: &mut String, values: &[f64], n: usize) {
    push_values(line, values);
    for i in values.len()..n {
        if i > 0 {
            line.push(',');
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(cmd: Vec<f64>) -> Row {
        Row {
            time_s: 0.5,
            state: "holding",
            q: vec![0.1, 0.2],
            cmd_mode: if cmd.is_empty() { "hold" } else { "position" },
            cmd,
            wrench_sensor: [1.0; 6],
            wrench_world: [2.0; 6],
            tool_position: [0.3, 0.4, 0.5],
            zxz: [0.0, 1.0, 0.0],
            rcm_error: 1e-4,
            trocar_force: 0.25,
            what_if: None,
        }
    }

    #[test]
    fn every_line_has_as_many_fields_as_the_header() {
        let s = Signals {
            joints: 2,
            rows: vec![row(vec![0.1, 0.2]), row(vec![])],
        };
        let dir = tempfile::tempdir().expect("temp dir");
        let path = s.write_csv(dir.path()).expect("written");
        let text = std::fs::read_to_string(path).expect("read");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        let fields = lines[0].split(',').count();
        assert_eq!(fields, 2 + 2 + 1 + 2 + 20);
        for l in &lines[1..] {
            assert_eq!(l.split(',').count(), fields, "{l}");
        }
        // The hold row leaves its command fields empty.
        assert!(lines[2].contains(",hold,,,"), "{}", lines[2]);
        // Values are the exact shortest round-trip text.
        assert!(lines[1].starts_with("0.5,holding,0.1,0.2,position,0.1,0.2,"));
    }
}
