//! Showing progress: an indicatif bar on a terminal, plain log lines
//! otherwise. It consumes events; it decides nothing.
use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use crate::rl::train::TrainEvent;

/// The display for one training run.
pub struct TrainProgress {
    bar: Option<ProgressBar>,
    label: String,
    last_line: Instant,
    started: Instant,
    start_iteration: u64,
}

impl TrainProgress {
    /// A bar when stderr is a terminal, else plain lines at most every 5 s.
    pub fn new(label: String, total: u64) -> TrainProgress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total);
            bar.set_style(
                ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} it  {msg}  ETA {eta}")
                    .expect("template")
                    .progress_chars("=> "),
            );
            bar.set_prefix(label.clone());
            bar.enable_steady_tick(Duration::from_millis(250));
            bar
        });
        TrainProgress { bar, label, last_line: Instant::now(), started: Instant::now(), start_iteration: 0 }
    }

    /// Shows one event.
    pub fn show(&mut self, event: &TrainEvent) {
        match event {
            TrainEvent::Resumed { iteration } => {
                self.start_iteration = *iteration;
                self.line(format!("resuming from the checkpoint at iteration {iteration}"));
                if let Some(b) = &self.bar {
                    b.set_position(*iteration);
                    b.reset_eta();
                }
            }
            TrainEvent::Iteration { iteration, total, recent_success, .. } => {
                let msg = match recent_success {
                    Some(s) => format!("recent success {:5.1}%", 100.0 * s),
                    None => String::new(),
                };
                match &self.bar {
                    Some(b) => {
                        b.set_position(*iteration);
                        b.set_message(msg);
                    }
                    None if self.last_line.elapsed() >= Duration::from_secs(5) || iteration == total => {
                        let done = iteration - self.start_iteration;
                        let rate = done as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
                        let eta = (total - iteration) as f64 / rate.max(1e-9);
                        eprintln!("{} iteration {iteration}/{total}  {msg}  {rate:.0} it/s  ETA {eta:.0} s", self.label);
                        self.last_line = Instant::now();
                    }
                    None => {}
                }
            }
            TrainEvent::Curve(p) => {
                let n = p.episodes.max(1) as f64;
                self.line(format!(
                    "eval at {} on {}: success {:.1}%, collision {:.1}%, timeout {:.1}% over {} episodes",
                    p.iteration,
                    p.task,
                    100.0 * p.successes as f64 / n,
                    100.0 * p.collisions as f64 / n,
                    100.0 * p.timeouts as f64 / n,
                    p.episodes
                ));
            }
            TrainEvent::Checkpoint { iteration, path, .. } => {
                self.line(format!("checkpoint at {iteration}: {}", path.display()));
            }
        }
    }

    fn line(&self, text: String) {
        match &self.bar {
            Some(b) => b.println(format!("{} {text}", self.label)),
            None => eprintln!("{} {text}", self.label),
        }
    }

    /// Clears the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// The display for a sweep: one bar for the whole sweep with an ETA and one
/// line per running worker on a terminal; plain log lines otherwise.
pub struct SweepProgress {
    multi: Option<indicatif::MultiProgress>,
    overall: Option<ProgressBar>,
    workers: std::collections::HashMap<String, ProgressBar>,
    labels: std::collections::HashMap<String, String>,
    done: u64,
    last_line: std::collections::HashMap<String, Instant>,
}

impl SweepProgress {
    pub fn new() -> SweepProgress {
        let tty = std::io::stderr().is_terminal();
        let multi = tty.then(indicatif::MultiProgress::new);
        SweepProgress { multi, overall: None, workers: Default::default(), labels: Default::default(), done: 0, last_line: Default::default() }
    }

    fn overall(&mut self, total: usize) -> Option<&ProgressBar> {
        if self.overall.is_none() {
            if let Some(m) = &self.multi {
                let bar = m.add(ProgressBar::new(total as u64));
                bar.set_style(ProgressStyle::with_template("sweep [{bar:30}] {pos}/{len} jobs  {elapsed} elapsed, ETA {eta}").expect("template").progress_chars("=> "));
                self.overall = Some(bar);
            }
        }
        self.overall.as_ref()
    }

    fn line(&self, text: String) {
        match &self.multi {
            Some(m) => {
                let _ = m.println(text);
            }
            None => eprintln!("{text}"),
        }
    }

    /// Shows one event of a sweep with `total` jobs to run.
    pub fn show(&mut self, event: &crate::exec::JobEvent, total: usize) {
        use crate::exec::JobEvent as E;
        let _ = self.overall(total);
        match event {
            E::Started { job, worker, label } => {
                self.labels.insert(job.clone(), label.clone());
                if let Some(m) = &self.multi {
                    let bar = m.add(ProgressBar::new_spinner());
                    bar.set_style(ProgressStyle::with_template("  worker {prefix}: {msg}").expect("template"));
                    bar.set_prefix(worker.to_string());
                    bar.set_message(label.clone());
                    self.workers.insert(job.clone(), bar);
                } else {
                    eprintln!("started  {label} (worker {worker})");
                }
            }
            E::Progress { job, iteration, total: t, recent_success } => {
                let label = self.labels.get(job).cloned().unwrap_or_default();
                let rate = recent_success.map(|s| format!(", recent success {:.0}%", 100.0 * s)).unwrap_or_default();
                let msg = format!("{label}: iteration {iteration}/{t}{rate}");
                match self.workers.get(job) {
                    Some(bar) => bar.set_message(msg),
                    None => {
                        let due = self.last_line.get(job).is_none_or(|t| t.elapsed() >= Duration::from_secs(10));
                        if due {
                            eprintln!("progress {msg}");
                            self.last_line.insert(job.clone(), Instant::now());
                        }
                    }
                }
            }
            E::Finished { job, seconds } => {
                self.done += 1;
                let label = self.labels.remove(job).unwrap_or_default();
                if let Some(bar) = self.workers.remove(job) {
                    bar.finish_and_clear();
                }
                if let Some(o) = &self.overall {
                    o.set_position(self.done);
                }
                self.line(format!("done     {label} in {seconds:.1} s ({}/{total})", self.done));
            }
            E::Failed { job, error, .. } => {
                let label = self.labels.remove(job).unwrap_or_default();
                if let Some(bar) = self.workers.remove(job) {
                    bar.finish_and_clear();
                }
                self.line(format!("FAILED   {label}: {error}"));
            }
            E::Interrupted { job } => {
                let label = self.labels.remove(job).unwrap_or_default();
                if let Some(bar) = self.workers.remove(job) {
                    bar.finish_and_clear();
                }
                self.line(format!("stopped  {label} (checkpointed)"));
            }
            E::Curve { .. } | E::Checkpoint { .. } | E::Evaluated { .. } => {}
        }
    }

    pub fn finish(&self) {
        if let Some(o) = &self.overall {
            o.finish_and_clear();
        }
    }
}

impl Default for SweepProgress {
    fn default() -> Self {
        SweepProgress::new()
    }
}
