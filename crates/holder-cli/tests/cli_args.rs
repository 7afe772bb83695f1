//! No argument makes `holder` panic: hostile numbers (negative, zero, NaN, infinite, beyond
//! `f64`, not numbers) and words outside the closed sets, in every option of `ctl`, `up` and
//! `bench loop`, drawn at random (seeded) together with valid ones. Each invocation ends with a
//! usage error (exit status 2) naming the argument, or, where every argument is valid, with
//! `ctl`'s failure to reach a daemon that is not there (1); never a panic (101) or a signal.

use std::process::Command;

const HOSTILE: [&str; 9] = ["-1", "0", "nan", "inf", "-inf", "1e400", "abc", "", "-0"];
/// Valid numbers ("86401" is valid as a depth, and more than a day as a time: a usage error).
const VALID: [&str; 4] = ["0.5", "2", "1e-3", "86401"];

/// A small deterministic generator (xorshift).
struct Draw(u64);

impl Draw {
    fn pick<'a>(&mut self, from: &[&'a str]) -> &'a str {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        from[(self.0 % from.len() as u64) as usize]
    }
}

fn run(args: &[String], root: &std::path::Path) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_holder"))
        .args(args)
        .env("HOLDER_IPC_ROOT", root)
        .output()
        .expect("holder runs");
    let code = out.status.code().unwrap_or(-1);
    (code, String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn no_argument_makes_holder_panic() {
    let dir = tempfile::tempdir().unwrap();
    // No daemon there: a valid request fails at once, with exit status 1.
    let root = dir.path().join("no-instance");
    let mut draw = Draw(0x9e37_79b9_7f4a_7c15);
    let numbers: Vec<&str> = HOSTILE.iter().chain(VALID.iter()).copied().collect();
    let (mut usage, mut unreachable) = (0, 0);
    for case in 0..120 {
        let mut args: Vec<String> = Vec::new();
        let mut any_hostile = false;
        let mut number = |draw: &mut Draw, args: &mut Vec<String>| {
            let x = draw.pick(&numbers);
            any_hostile |= HOSTILE.contains(&x);
            args.push(x.to_string());
        };
        match case % 4 {
            0 | 1 => {
                args.push("ctl".into());
                match draw.pick(&["status", "register", "deadman", "register-pivot", "tare"]) {
                    "register" => {
                        args.push("register".into());
                        number(&mut draw, &mut args);
                    }
                    "deadman" => {
                        args.push("deadman".into());
                        number(&mut draw, &mut args);
                    }
                    "register-pivot" => {
                        args.push("register-pivot".into());
                        args.push(draw.pick(&["start", "finish", "middle", ""]).into());
                    }
                    other => args.push(other.into()),
                }
                args.push("--timeout".into());
                number(&mut draw, &mut args);
            }
            2 => {
                args.extend(["up".into(), "--log".into()]);
                args.push(dir.path().join("x.mcap").display().to_string());
                for option in ["--rate", "--duration"] {
                    args.push(option.into());
                    number(&mut draw, &mut args);
                }
                args.extend(["--level".into(), draw.pick(&["servo", "fast", ""]).into()]);
                // `up` with every argument valid would run the whole system: keep one hostile.
                args.extend(["--mode".into(), "sometimes".into()]);
                any_hostile = true;
            }
            _ => {
                args.extend(["bench".into(), "loop".into()]);
                for option in ["--rate", "--seconds", "--reference-seconds"] {
                    args.push(option.into());
                    number(&mut draw, &mut args);
                }
                args.extend(["--rounds".into(), draw.pick(&["0", "1", "-2", "x"]).into()]);
                args.extend(["--wake".into(), "sometimes".into()]);
                any_hostile = true;
            }
        }
        let (code, stderr) = run(&args, &root);
        assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
        match code {
            2 => {
                assert!(
                    stderr.contains("invalid value") || stderr.contains("error"),
                    "{args:?}: {stderr}"
                );
                usage += 1;
            }
            1 if !any_hostile => {
                assert!(stderr.contains("no holder instance"), "{args:?}: {stderr}");
                unreachable += 1;
            }
            other => panic!("{args:?}: exit status {other}: {stderr}"),
        }
    }
    assert!(
        usage > 60 && unreachable > 0,
        "{usage} usage errors, {unreachable} unreachable"
    );
}
