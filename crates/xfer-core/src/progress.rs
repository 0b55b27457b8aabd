//! Showing a sweep's progress: one indicatif bar for the whole sweep on a
//! terminal (the expected work done, not the jobs), a line per running
//! worker, and plain log lines otherwise. It consumes the sweep's events;
//! it decides nothing.
use std::collections::HashMap;
use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use crate::exec::{Exit, JobEvent};
use crate::plan::JobId;
use crate::sweep::{PlannedJob, Reconciled};

/// The display for a sweep: one bar for the whole sweep, drawn from the
/// start, and one line per running worker on a terminal; plain log lines
/// otherwise. The bar counts expected work (`plan::cost`: iterations and
/// evaluation episodes at per-task rates), not jobs, so a 1 s evaluation
/// weighs what it costs against a 150 s run; its ETA is the work left at the
/// rate measured so far.
pub struct SweepProgress {
    multi: Option<indicatif::MultiProgress>,
    overall: Option<ProgressBar>,
    workers: HashMap<JobId, ProgressBar>,
    jobs: HashMap<JobId, PlannedJob>,
    /// Expected work of finished jobs, and of the running ones so far.
    finished_cost: f64,
    running_cost: HashMap<JobId, f64>,
    total_cost: f64,
    total: usize,
    done: usize,
    started: Instant,
    last_line: Instant,
}

impl SweepProgress {
    pub fn new() -> SweepProgress {
        let tty = std::io::stderr().is_terminal();
        let multi = tty.then(indicatif::MultiProgress::new);
        SweepProgress {
            multi,
            overall: None,
            workers: HashMap::new(),
            jobs: HashMap::new(),
            finished_cost: 0.0,
            running_cost: HashMap::new(),
            total_cost: 0.0,
            total: 0,
            done: 0,
            started: Instant::now(),
            last_line: Instant::now(),
        }
    }

    /// What the sweep will run; draws the bar.
    pub fn plan(&mut self, jobs: &[PlannedJob]) {
        self.total = jobs.len();
        // + 0.0: an empty f64 sum is -0.0, printed "-0".
        self.total_cost = jobs.iter().map(|j| j.cost).sum::<f64>() + 0.0;
        self.jobs = jobs.iter().map(|j| (j.id.clone(), j.clone())).collect();
        self.started = Instant::now();
        if let Some(m) = &self.multi {
            let bar = m.add(ProgressBar::new(((self.total_cost * 1000.0) as u64).max(1)));
            bar.set_style(
                ProgressStyle::with_template("sweep [{bar:30}] {percent:>3}% of the expected work  {msg}  {elapsed} elapsed, ETA {eta}")
                    .expect("template")
                    .progress_chars("=> "),
            );
            bar.set_message(format!("0/{} jobs", self.total));
            bar.enable_steady_tick(Duration::from_millis(500));
            self.overall = Some(bar);
        } else {
            eprintln!(
                "sweep: {} job(s) to run, about {:.0} s of work for one worker",
                self.total, self.total_cost
            );
        }
    }

    /// What reconciling the store with the job folders found.
    pub fn reconciled(&mut self, r: &Reconciled) {
        if let Some(line) = r.summary() {
            self.line(line);
        }
        for p in &r.discarded {
            self.line(format!(
                "warning: {} failed verification and was moved aside",
                p.display()
            ));
        }
    }

    fn line(&self, text: String) {
        match &self.multi {
            Some(m) => {
                let _ = m.println(text);
            }
            None => eprintln!("{text}"),
        }
    }

    fn work_done(&self) -> f64 {
        self.finished_cost + self.running_cost.values().sum::<f64>()
    }

    fn update_overall(&mut self) {
        let work = self.work_done().min(self.total_cost);
        if let Some(o) = &self.overall {
            o.set_position((work * 1000.0) as u64);
            o.set_message(format!("{}/{} jobs", self.done, self.total));
        } else if self.last_line.elapsed() >= Duration::from_secs(30) && work > 0.0 {
            let elapsed = self.started.elapsed().as_secs_f64();
            let eta = (self.total_cost - work) * elapsed / work;
            eprintln!(
                "sweep: {:.0}% of the expected work, {}/{} jobs, ETA {eta:.0} s",
                100.0 * work / self.total_cost.max(1e-9),
                self.done,
                self.total
            );
            self.last_line = Instant::now();
        }
    }

    /// Shows one event of the sweep.
    pub fn show(&mut self, event: &JobEvent) {
        use JobEvent as E;
        match event {
            E::Started { job, worker, label } => {
                if let Some(m) = &self.multi {
                    let bar = m.add(ProgressBar::new_spinner());
                    bar.set_style(
                        ProgressStyle::with_template("  worker {prefix}: {msg}").expect("template"),
                    );
                    bar.set_prefix(if *worker == usize::MAX {
                        "-".to_owned()
                    } else {
                        worker.to_string()
                    });
                    bar.set_message(label.clone());
                    self.workers.insert(job.clone(), bar);
                } else {
                    eprintln!("started  {label} (worker {worker})");
                }
            }
            E::Progress {
                job,
                iteration,
                total,
                recent_success,
            } => {
                let Some(planned) = self.jobs.get(job) else {
                    return;
                };
                let span = total.saturating_sub(planned.start).max(1) as f64;
                let fraction = (iteration.saturating_sub(planned.start) as f64 / span).min(1.0);
                self.running_cost
                    .insert(job.clone(), fraction * planned.cost);
                let rate = recent_success
                    .map(|s| format!(", recent success {:.0}%", 100.0 * s))
                    .unwrap_or_default();
                let msg = format!("{}: iteration {iteration}/{total}{rate}", planned.label);
                if let Some(bar) = self.workers.get(job) {
                    bar.set_message(msg);
                }
                self.update_overall();
            }
            E::Journal { .. } => {}
            E::Submitted {
                job,
                name,
                slurm_id: Some(id),
            } => {
                let label = self
                    .jobs
                    .get(job)
                    .map(|j| j.label.clone())
                    .unwrap_or_else(|| job.to_string());
                self.line(format!("submitted {label} as Slurm job {id} ({name})"));
            }
            E::Submitted { .. } => {}
            E::Exited {
                job, exit, seconds, ..
            } => {
                self.running_cost.remove(job);
                let label = self
                    .jobs
                    .get(job)
                    .map(|j| j.label.clone())
                    .unwrap_or_else(|| job.to_string());
                if let Some(bar) = self.workers.remove(job) {
                    bar.finish_and_clear();
                }
                match exit {
                    Exit::Done => {
                        self.done += 1;
                        self.finished_cost += self.jobs.get(job).map_or(0.0, |j| j.cost);
                        self.line(format!(
                            "done     {label} in {seconds:.1} s ({}/{})",
                            self.done, self.total
                        ));
                    }
                    Exit::Failed(error) => self.line(format!("FAILED   {label}: {error}")),
                    Exit::Interrupted => self.line(format!("stopped  {label} (checkpointed)")),
                    Exit::Stalled { retried: true, .. } => self.line(format!(
                        "STALLED  {label}: {}; it resumes from its last checkpoint",
                        exit.error().unwrap_or_default()
                    )),
                    Exit::Stalled { retried: false, .. } => self.line(format!(
                        "STALLED  {label}: {}",
                        exit.error().unwrap_or_default()
                    )),
                }
                self.update_overall();
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn planned(id: &str, cost: f64, start: u64) -> PlannedJob {
        PlannedJob {
            id: JobId::new(id),
            label: id.to_owned(),
            cost,
            start,
        }
    }

    #[test]
    fn the_work_done_weighs_each_job_by_its_expected_cost() {
        let mut p = SweepProgress::new();
        p.plan(&[planned("eval", 1.0, 0), planned("train", 3.0, 200)]);
        assert_eq!(p.work_done(), 0.0);
        // A run resumed at 200 of 1000 is half done at 600.
        p.show(&JobEvent::Progress {
            job: JobId::new("train"),
            iteration: 600,
            total: 1000,
            recent_success: None,
        });
        assert_eq!(p.work_done(), 1.5);
        p.show(&JobEvent::Exited {
            job: JobId::new("eval"),
            exit: Exit::Done,
            seconds: 0.5,
            stderr: String::new(),
        });
        assert_eq!((p.work_done(), p.done), (2.5, 1));
        // A failed job's work is not counted as done.
        p.show(&JobEvent::Exited {
            job: JobId::new("train"),
            exit: Exit::Failed("boom".into()),
            seconds: 1.0,
            stderr: String::new(),
        });
        assert_eq!((p.work_done(), p.done), (1.0, 1));
    }
}
