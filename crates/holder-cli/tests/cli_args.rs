//! No argument makes `holder` panic, and a bad one is named: hostile numbers (negative, zero,
//! NaN, infinite, beyond `f64`, not numbers) and words outside the closed sets, each in turn in
//! one option of `ctl`, `up` or `bench loop` among valid ones, drawn at random (seeded). Each
//! invocation with a hostile value ends with a usage error (exit status 2) that names that
//! option; one with every value valid ends, for `ctl`, with its failure to reach a daemon that
//! is not there (1). Never a panic (101) or a signal.

use std::process::Command;

const HOSTILE_NUMBERS: [&str; 9] = ["-1", "0", "nan", "inf", "-inf", "1e400", "abc", "", "-0"];
const VALID_NUMBERS: [&str; 3] = ["0.5", "2", "1e-3"];

/// A small deterministic generator (xorshift).
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    fn pick<'a>(&mut self, from: &[&'a str]) -> &'a str {
        from[(self.next() % from.len() as u64) as usize]
    }
}

/// An option of a command: its flag (or a positional's name as clap shows it), its valid values
/// and its hostile ones.
struct Opt {
    flag: &'static str,
    shown: &'static str,
    valid: &'static [&'static str],
    hostile: &'static [&'static str],
}

const fn number(flag: &'static str, shown: &'static str) -> Opt {
    Opt {
        flag,
        shown,
        valid: &VALID_NUMBERS,
        hostile: &HOSTILE_NUMBERS,
    }
}

/// Builds the arguments with option `bad` (if any) given a hostile value, the rest valid.
fn build(draw: &mut Draw, head: &[&str], opts: &[Opt], bad: Option<usize>) -> Vec<String> {
    let mut args: Vec<String> = head.iter().map(|s| s.to_string()).collect();
    for (i, o) in opts.iter().enumerate() {
        let value = if Some(i) == bad {
            draw.pick(o.hostile)
        } else {
            draw.pick(o.valid)
        };
        if !o.flag.is_empty() {
            args.push(o.flag.into());
        }
        args.push(value.into());
    }
    args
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
fn no_argument_makes_holder_panic_and_a_bad_one_is_named() {
    let dir = tempfile::tempdir().unwrap();
    // No daemon there: a valid request fails at once, with exit status 1.
    let root = dir.path().join("no-instance");
    let log = dir.path().join("x.mcap").display().to_string();
    let log: &'static str = Box::leak(log.into_boxed_str());
    let timeout = number("--timeout", "--timeout");
    let commands: Vec<(Vec<&str>, Vec<Opt>, bool)> = vec![
        (
            vec!["ctl", "status"],
            vec![number("--timeout", "--timeout")],
            true,
        ),
        (
            vec!["ctl", "register"],
            vec![number("", "DEPTH_M"), timeout],
            true,
        ),
        (
            vec!["ctl", "deadman"],
            vec![Opt {
                valid: &["0.5", "1e-3"],
                ..number("", "SECONDS")
            }],
            false,
        ),
        (
            vec!["ctl", "register-pivot"],
            vec![Opt {
                flag: "",
                shown: "STEP",
                valid: &["start", "finish"],
                hostile: &["middle", "", "START"],
            }],
            true,
        ),
        (
            vec!["up", "--log", log],
            vec![
                number("--rate", "--rate"),
                number("--duration", "--duration"),
                Opt {
                    flag: "--level",
                    shown: "--level",
                    valid: &["servo", "command"],
                    hostile: &["fast", ""],
                },
                Opt {
                    flag: "--mode",
                    shown: "--mode",
                    valid: &["lockstep"],
                    hostile: &["sometimes", ""],
                },
            ],
            false,
        ),
        (
            vec!["bench", "loop"],
            vec![
                number("--rate", "--rate"),
                number("--seconds", "--seconds"),
                number("--reference-seconds", "--reference-seconds"),
                Opt {
                    flag: "--rounds",
                    shown: "--rounds",
                    valid: &["1", "3"],
                    hostile: &["0", "-2", "x"],
                },
                Opt {
                    flag: "--wake",
                    shown: "--wake",
                    valid: &["wait"],
                    hostile: &["sometimes"],
                },
            ],
            false,
        ),
    ];
    let mut draw = Draw(0x9e37_79b9_7f4a_7c15);
    let (mut named, mut unreachable) = (0, 0);
    for case in 0..150 {
        let (head, opts, may_run) = &commands[case % commands.len()];
        // `up` and `bench loop` with every value valid would run the whole system, and
        // `deadman` would wait: those always get one hostile value.
        let bad = if *may_run && draw.next().is_multiple_of(4) {
            None
        } else {
            Some((draw.next() % opts.len() as u64) as usize)
        };
        let args = build(&mut draw, head, opts, bad);
        let (code, stderr) = run(&args, &root);
        assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
        match bad {
            Some(i) => {
                let shown = opts[i].shown;
                assert_eq!(code, 2, "{args:?}: exit status {code}: {stderr}");
                // clap names the argument, or (for "-1" and the like, read as a flag) the value.
                assert!(
                    stderr.contains(shown) || stderr.contains("unexpected argument"),
                    "{args:?}: the error names {shown}: {stderr}"
                );
                named += 1;
            }
            None => {
                assert_eq!(code, 1, "{args:?}: {stderr}");
                assert!(stderr.contains("no holder instance"), "{args:?}: {stderr}");
                unreachable += 1;
            }
        }
    }
    assert!(
        named > 100 && unreachable > 5,
        "{named} named, {unreachable} unreachable"
    );
}
