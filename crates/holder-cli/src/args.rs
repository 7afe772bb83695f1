//! The command line's shared vocabulary: the closed sets of words the commands take (with their
//! possible values in `--help`, and a usage error, exit status 2, for any other word: the level
//! is holderd's `controller::Level`, the time mode holder-sim's `process::TimeMode`, the wake-up
//! holderd's `config::Wake`) and the parsers of numbers that must be finite and positive, so that no
//! argument reaches a command it could make panic.

use clap::ValueEnum;

/// How holderd waits for the robot's joint state: its configuration's own `realtime.wake`.
pub use holderd::config::Wake;

/// The word a value of a closed set is written as, on the command line and in the
/// configuration.
pub fn word<T: ValueEnum>(value: T) -> String {
    value
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default()
}

/// A finite positive number.
pub fn positive_number(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        Ok(x) => Err(format!("must be a finite positive number, not {x}")),
        Err(e) => Err(format!("not a number: {e}")),
    }
}

/// A duration in seconds: finite, positive and at most a day (so that it always makes a
/// `Duration`).
pub fn positive_seconds(text: &str) -> Result<f64, String> {
    let x = positive_number(text)?;
    if x > 86_400.0 {
        return Err(format!("{x} s is more than a day"));
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_that_are_not_finite_and_positive_are_refused_with_the_reason() {
        for bad in ["-1", "0", "nan", "NaN", "inf", "-inf", "1e400", "x", ""] {
            assert!(positive_number(bad).is_err(), "{bad}");
        }
        assert_eq!(positive_number("2.5"), Ok(2.5));
        assert!(
            positive_seconds("86401")
                .unwrap_err()
                .contains("more than a day")
        );
        assert_eq!(positive_seconds("0.5"), Ok(0.5));
    }

    #[test]
    fn the_words_are_the_configurations() {
        assert_eq!(word(holderd::controller::Level::Servo), "servo");
        assert_eq!(word(holder_sim::process::TimeMode::Lockstep), "lockstep");
        assert_eq!(word(Wake::Spin), "spin");
    }
}
