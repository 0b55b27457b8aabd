//! Showing one training run's progress (`xfer train`): an indicatif bar on a
//! terminal, plain log lines otherwise. It consumes the run's events; it
//! decides nothing. A sweep's display is the core's (`xfer_core::progress`).
use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use crate::rl::train::TrainEvent;
pub use xfer_core::progress::SweepProgress;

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
                ProgressStyle::with_template(
                    "{prefix} [{bar:30}] {pos}/{len} it  {msg}  ETA {eta}",
                )
                .expect("template")
                .progress_chars("=> "),
            );
            bar.set_prefix(label.clone());
            bar.enable_steady_tick(Duration::from_millis(250));
            bar
        });
        TrainProgress {
            bar,
            label,
            last_line: Instant::now(),
            started: Instant::now(),
            start_iteration: 0,
        }
    }

    /// Shows one event.
    pub fn show(&mut self, event: &TrainEvent) {
        match event {
            TrainEvent::Resumed { iteration } => {
                self.start_iteration = *iteration;
                self.line(format!(
                    "resuming from the checkpoint at iteration {iteration}"
                ));
                if let Some(b) = &self.bar {
                    b.set_position(*iteration);
                    b.reset_eta();
                }
            }
            TrainEvent::Iteration {
                iteration,
                total,
                recent_success,
                ..
            } => {
                let msg = match recent_success {
                    Some(s) => format!("recent success {:5.1}%", 100.0 * s),
                    None => String::new(),
                };
                match &self.bar {
                    Some(b) => {
                        b.set_position(*iteration);
                        b.set_message(msg);
                    }
                    None if self.last_line.elapsed() >= Duration::from_secs(5)
                        || iteration == total =>
                    {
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
            TrainEvent::Checkpoint {
                iteration,
                path,
                stop,
                ..
            } => {
                let why = if *stop { " (where it stopped)" } else { "" };
                self.line(format!(
                    "checkpoint at {iteration}{why}: {}",
                    path.display()
                ));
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
