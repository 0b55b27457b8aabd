//! The `executor` section: which executor runs the jobs, its Slurm
//! settings, and the stall settings either executor applies.

use serde_yaml::Value;

use super::checker::*;
use super::model::{SlurmOptions, StallSettings};

const EXECUTOR_KEYS: &[&str] = &[
    "kind",
    "partition",
    "time",
    "cpus",
    "mem",
    "account",
    "sbatch_args",
    "signal_before",
    "max_requeues",
    "poll",
    "stall_timeout",
    "stall_retries",
];

/// The most `executor.stall_timeout` may be: a week.
pub const MAX_STALL_TIMEOUT_S: f64 = 7.0 * 86_400.0;

/// Checks a stall timeout given in seconds (the spec's or `--stall-timeout`'s):
/// a positive, finite number of at most a week.
pub fn check_stall_timeout(seconds: f64) -> Result<f64, String> {
    if !seconds.is_finite() {
        Err(format!("{seconds}: must be a finite number of seconds"))
    } else if seconds <= 0.0 {
        Err(format!("{seconds}: must be a positive number of seconds"))
    } else if seconds > MAX_STALL_TIMEOUT_S {
        Err(format!("{seconds}: is more than a week"))
    } else {
        Ok(seconds)
    }
}

/// The `executor` section's stall settings (for either executor).
pub(super) fn stall_settings(c: &mut Checker<'_>, v: &Value) -> StallSettings {
    let mut out = StallSettings::default();
    let Value::Mapping(m) = v else { return out };
    let hint = || {
        Some("give the seconds without progress after which a job is killed and retried, e.g. stall_timeout: 600; leave it out for the default from the cost model".to_owned())
    };
    if let Some(v) = m.get("stall_timeout") {
        let p = "executor.stall_timeout";
        match v.as_f64() {
            Some(x) => match check_stall_timeout(x) {
                Ok(x) => out.timeout_s = Some(x),
                Err(e) => c.at_value(p, format!("`{p}` = {e}"), hint()),
            },
            None => c.at_value(
                p,
                format!("`{p}` must be a number of seconds, found {}", show(v)),
                hint(),
            ),
        }
    }
    if let Some(v) = m.get("stall_retries") {
        out.retries = c
            .uint(v, "executor.stall_retries", 0, 100)
            .unwrap_or(out.retries as u64) as u32;
    }
    out
}

/// The `executor` section: `Some` Slurm options when `kind: slurm`.
pub(super) fn executor(c: &mut Checker<'_>, v: &Value) -> Option<SlurmOptions> {
    let m = c.mapping(v, "executor", "kind and Slurm settings")?.clone();
    c.keys(&m, "executor", EXECUTOR_KEYS);
    let mut o = SlurmOptions::default();
    let text = |c: &mut Checker<'_>, k: &str| -> Option<String> {
        let v = m.get(k)?;
        match v {
            Value::String(s) => Some(s.clone()),
            Value::Number(n) => Some(n.to_string()),
            _ => {
                c.at_value(
                    &format!("executor.{k}"),
                    format!("`executor.{k}` must be text, found {}", show(v)),
                    None,
                );
                None
            }
        }
    };
    let slurm = match text(c, "kind").as_deref() {
        None | Some("local") => false,
        Some("slurm") => true,
        Some(other) => {
            c.at_value(
                "executor.kind",
                format!("unknown executor `{other}`"),
                Some("use local or slurm".into()),
            );
            false
        }
    };
    o.partition = text(c, "partition");
    o.time = text(c, "time");
    o.mem = text(c, "mem");
    o.account = text(c, "account");
    if let Some(v) = m.get("cpus") {
        o.cpus = c.uint(v, "executor.cpus", 1, 1024).unwrap_or(1) as u32;
    }
    if let Some(v) = m.get("signal_before") {
        o.signal_s = c
            .uint(v, "executor.signal_before", 0, 86_400)
            .unwrap_or(300) as u32;
    }
    if let Some(v) = m.get("max_requeues") {
        o.max_requeues = c.uint(v, "executor.max_requeues", 0, 100).unwrap_or(3) as u32;
    }
    if let Some(v) = m.get("poll") {
        o.poll_s = c.uint(v, "executor.poll", 1, 3600).unwrap_or(5) as f64;
    }
    if let Some(v) = m.get("sbatch_args") {
        match v.as_sequence() {
            Some(list) if list.iter().all(|a| a.is_string()) => {
                o.extra = list
                    .iter()
                    .filter_map(|a| a.as_str().map(str::to_owned))
                    .collect()
            }
            _ => c.at_value(
                "executor.sbatch_args",
                "`executor.sbatch_args` must be a list of sbatch arguments",
                Some("e.g. sbatch_args: [\"--qos=long\"]".into()),
            ),
        }
    }
    slurm.then_some(o)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::validate::parse;
    use crate::spec::{Spec, SpecErrors};
    use std::path::Path;

    fn spec(executor: &str) -> Result<Spec, SpecErrors> {
        parse(&format!("executor: {executor}\nstages:\n  a:\n    train: {{ task: right, iterations: 5 }}\n"), Path::new("s.yaml"))
    }

    #[test]
    fn stall_settings_apply_to_either_executor_and_default_to_the_cost_model() {
        let s = spec("{ kind: local }").unwrap();
        assert_eq!(
            s.stall,
            StallSettings {
                timeout_s: None,
                retries: 2
            }
        );
        assert!(s.executor.is_none());
        let s = spec("{ stall_timeout: 2.5, stall_retries: 0 }").unwrap();
        assert_eq!(
            s.stall,
            StallSettings {
                timeout_s: Some(2.5),
                retries: 0
            }
        );
        let s = spec("{ kind: slurm, stall_timeout: 600 }").unwrap();
        assert_eq!(
            (s.stall.timeout_s, s.executor.is_some()),
            (Some(600.0), true)
        );
    }

    #[test]
    fn a_stall_timeout_must_be_a_positive_finite_number_of_seconds() {
        for (given, says) in [
            (
                "0",
                "`executor.stall_timeout` = 0: must be a positive number of seconds",
            ),
            ("-3", "= -3: must be a positive"),
            (".inf", "= inf: must be a finite number of seconds"),
            (".nan", "= NaN: must be a finite number"),
            ("1000000000", "is more than a week"),
            ("soon", "must be a number of seconds, found soon"),
            ("[5]", "must be a number of seconds"),
        ] {
            let errors = spec(&format!("{{ stall_timeout: {given} }}"))
                .unwrap_err()
                .0;
            assert_eq!(errors.len(), 1, "{given}: {errors:?}");
            let text = errors[0].to_string();
            assert!(
                text.starts_with("s.yaml:1:28: ")
                    && text.contains(says)
                    && text.contains("hint: give the seconds"),
                "{given}: {text}"
            );
        }
        let errors = spec("{ stall_retries: -1 }").unwrap_err().0;
        assert!(
            errors[0]
                .to_string()
                .contains("`executor.stall_retries` must be a whole number"),
            "{errors:?}"
        );
        assert_eq!(check_stall_timeout(0.5), Ok(0.5));
    }
}
