//! The configuration: the documented example equals the defaults, and bad files are refused
//! with the field and the line.

use std::path::{Path, PathBuf};

use holderd::config::{Config, ConfigError, Loaded};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn the_documented_example_is_exactly_the_defaults() {
    let loaded =
        Loaded::from_file(&root().join("config/holderd.toml")).expect("the example parses");
    let mut expected = Config::default();
    expected.robot.urdf = PathBuf::from("../models/ra605_710.urdf");
    assert_eq!(loaded.config, expected);
    assert!(
        loaded.urdf_path().exists(),
        "the example's URDF resolves: {}",
        loaded.urdf_path().display()
    );
    holderd::daemon::check(&loaded).expect("the example builds a controller");
}

fn refused(text: &str) -> (usize, String) {
    match Loaded::from_str(text, Path::new("bad.toml")) {
        Err(ConfigError::Parse { line, message, .. }) => (line, message),
        Err(ConfigError::Invalid {
            line,
            field,
            message,
            ..
        }) => (line, format!("{field}: {message}")),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("accepted:\n{text}"),
    }
}

#[test]
fn bad_files_name_the_field_and_the_line() {
    let (line, msg) = refused("[limits]\ndepth_min = 0.05\ndepth_max = 0.01\n");
    assert_eq!(line, 3);
    assert!(msg.contains("limits.depth_max"), "{msg}");
    let (line, msg) = refused("[controller]\n\nlevel = \"fast\"\n");
    assert_eq!(line, 3);
    assert!(
        msg.contains("controller.level") && msg.contains("fast"),
        "{msg}"
    );
    let (line, msg) = refused("[admittance]\nmass = \"heavy\"\n");
    assert_eq!(line, 2);
    assert!(msg.contains("invalid type"), "{msg}");
    let (line, msg) = refused("[admittance]\nmas = 2.0\n");
    assert_eq!(line, 2);
    assert!(
        msg.contains("unknown field") && msg.contains("mas"),
        "{msg}"
    );
    let (line, msg) = refused("[robot\nurdf = 1\n");
    assert_eq!(line, 1, "{msg}");
    let (line, msg) = refused("[log]\nchunk_ms = 5000\n");
    assert_eq!(line, 2);
    assert!(msg.contains("log.chunk_ms"), "{msg}");
    let (_, msg) = refused("[realtime]\nwake = \"spin\"\npriority = 80\n");
    assert!(
        msg.contains("softirq"),
        "spin under SCHED_FIFO refused with the reason: {msg}"
    );
    let (_, msg) = refused("[admittance]\ndamping = 0\n");
    assert!(msg.contains("admittance.damping"), "{msg}");
}

#[test]
fn a_tool_frame_that_does_not_exist_is_refused_at_check() {
    let text = format!(
        "[robot]\nurdf = {:?}\ntool_frame = \"no_such_link\"\n",
        root().join("models/ra605_710.urdf").display().to_string()
    );
    let loaded = Loaded::from_str(&text, Path::new("x.toml")).unwrap();
    let err = holderd::daemon::check(&loaded).unwrap_err();
    assert!(format!("{err:#}").contains("no_such_link"), "{err:#}");
}

#[test]
fn overrides_use_the_files_keys() {
    let loaded = Loaded::defaults()
        .with_overrides(&[
            "admittance.mass=1.0".into(),
            "controller.level=\"servo\"".into(),
        ])
        .unwrap();
    assert_eq!(loaded.config.admittance.mass, 1.0);
    assert_eq!(loaded.config.controller.level, "servo");
    assert!(
        Loaded::defaults()
            .with_overrides(&["admittance.mass=-1".into()])
            .is_err()
    );
    assert!(
        Loaded::defaults()
            .with_overrides(&["nonsense".into()])
            .is_err()
    );
}
