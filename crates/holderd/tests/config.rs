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
    assert_eq!(
        loaded.config.controller.level,
        holderd::controller::Level::Servo
    );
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

#[test]
fn the_still_threshold_follows_the_encoder_and_the_cycle_or_is_given() {
    let model = |loaded: &Loaded| {
        holder_model::load_file::<6>(&loaded.urdf_path(), &Default::default()).unwrap()
    };
    let threshold = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let loaded = Loaded::from_file(&root().join("config/holderd.toml"))
            .unwrap()
            .with_overrides(&sets)
            .unwrap();
        let m = model(&loaded);
        let (_, settings) = loaded.params::<6>(m.chain, m.tool).unwrap();
        settings.still.speed
    };
    // 50 counts of 2 pi / (131072 x 50) rad over the 50 ms filter.
    let r = std::f64::consts::TAU / (131072.0 * 50.0);
    assert_eq!(threshold(&[]), 50.0 * r / 0.05);
    // A finer encoder, a narrower band, a longer filter: each scales it.
    assert_eq!(
        threshold(&["robot.encoder_resolution_rad=1e-7"]),
        50.0 * 1e-7 / 0.05
    );
    assert_eq!(
        threshold(&["procedure.still_band_counts=10"]),
        10.0 * r / 0.05
    );
    assert_eq!(threshold(&["procedure.still_filter_s=0.1"]), 50.0 * r / 0.1);
    // A filter shorter than the cycle is none: the band over one cycle.
    assert_eq!(
        threshold(&["procedure.still_filter_s=0.0005", "robot.rate_hz=500"]),
        50.0 * r * 500.0
    );
    // Given outright (as logs written before carry it), it is taken as it is.
    assert_eq!(threshold(&["procedure.still_speed=0.01"]), 0.01);
    for bad in [
        "procedure.still_band_counts=0",
        "procedure.still_speed=-1",
        "robot.encoder_resolution_rad=0",
    ] {
        let err = Loaded::defaults()
            .with_overrides(&[bad.to_string()])
            .unwrap_err();
        let field = bad.split('=').next().unwrap();
        assert!(err.to_string().contains(field), "{bad}: {err}");
    }
}

#[test]
fn a_deployment_refuses_what_only_a_simulation_may_do() {
    let check = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Loaded::defaults()
            .with_overrides(&sets)
            .unwrap()
            .check_deployment()
    };
    assert!(check(&[]).is_ok(), "the defaults deploy");
    for (set, field) in [
        ("procedure.pairing=\"lockstep\"", "procedure.pairing"),
        (
            "procedure.deadman_latched=true",
            "procedure.deadman_latched",
        ),
        (
            "procedure.joint_state_timeout_ms=1000",
            "procedure.joint_state_timeout_ms",
        ),
        (
            "procedure.deadman_timeout_ms=2000",
            "procedure.deadman_timeout_ms",
        ),
        (
            "procedure.wrench_timeout_cycles=200",
            "procedure.wrench_timeout_cycles",
        ),
    ] {
        let err = check(&[set]).expect_err(set).to_string();
        assert!(err.contains(field), "{set}: {err}");
        assert!(
            check(&[set, "procedure.simulation=true"]).is_ok(),
            "{set} in a simulation"
        );
    }
    // The bounds themselves deploy; the sensor's is in time: 100 cycles at 1 kHz, 400 at 4 kHz.
    assert!(check(&["procedure.joint_state_timeout_ms=100"]).is_ok());
    assert!(check(&["procedure.wrench_timeout_cycles=400", "robot.rate_hz=4000"]).is_ok());
    assert!(check(&["procedure.wrench_timeout_cycles=101"]).is_err());
    // The daemon's own check refuses it too, before anything starts.
    let lockstep = Loaded::defaults()
        .with_overrides(&["procedure.pairing=\"lockstep\"".to_string()])
        .unwrap();
    let err = holderd::daemon::check(&lockstep).unwrap_err();
    assert!(format!("{err:#}").contains("simulation"), "{err:#}");
}

#[test]
fn every_closed_set_reads_back_its_words_and_refuses_others_by_name() {
    use holderd::config::{LogCompression, Pairing, Wake};
    use holderd::controller::Level;
    let read = |text: String| Loaded::from_str(&text, Path::new("t.toml")).unwrap();
    for level in [Level::Command, Level::Servo] {
        let l = read(format!("[controller]\nlevel = \"{level}\"\n"));
        assert_eq!(l.config.controller.level, level);
        assert!(l.effective_toml().contains(&format!("level = \"{level}\"")));
    }
    for pairing in [Pairing::Latest, Pairing::Lockstep] {
        let l = read(format!("[procedure]\npairing = \"{pairing}\"\n"));
        assert_eq!(l.config.procedure.pairing, pairing);
        assert!(
            l.effective_toml()
                .contains(&format!("pairing = \"{pairing}\""))
        );
    }
    for wake in [Wake::Wait, Wake::Spin] {
        let l = read(format!("[realtime]\nwake = \"{wake}\"\n"));
        assert_eq!(l.config.realtime.wake, wake);
    }
    for c in [
        LogCompression::Zstd,
        LogCompression::Lz4,
        LogCompression::None,
    ] {
        let l = read(format!("[log]\ncompression = \"{c}\"\n"));
        assert_eq!(l.config.log.compression, c);
        assert!(
            l.effective_toml()
                .contains(&format!("compression = \"{c}\""))
        );
    }
    for (text, field, word) in [
        (
            "[procedure]\npairing = \"sometimes\"\n",
            "procedure.pairing",
            "sometimes",
        ),
        ("[realtime]\nwake = \"nap\"\n", "realtime.wake", "nap"),
        ("[log]\ncompression = \"gzip\"\n", "log.compression", "gzip"),
    ] {
        let (line, msg) = refused(text);
        assert_eq!(line, 2, "{msg}");
        assert!(msg.contains(field) && msg.contains(word), "{msg}");
    }
}
