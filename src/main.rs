//! The `xfer` command line: parsing, dispatch, and printing errors. Built
//! twice: as `xfer`, which does not link libtorch, and as `xfer-engine`
//! (`src/engine.rs`), which does. `xfer` hands the commands that train, load
//! or play a network (`train`, `eval`, `sim`, `record`, `worker`) over to
//! `xfer-engine` beside it (the same process, by `exec`), so that `xfer sql`,
//! `plan`, `status`, `report`, `import` and the orchestrator of `run` start
//! without libtorch's static initialisers (about 0.3 CPU-s a process).
use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};

use xfer::error::{Error, UsageError};
use xfer::overrides;
use xfer::progress::{SweepProgress, TrainProgress};
use xfer::rl::{self, config::DqnConfig, train::TrainRequest};
use xfer::rng::{derive_seed, Rng};
use xfer::sim::geometry::Vec2;
use xfer::sim::policy::{Go, Policy, Random, Ttc};
use xfer::sim::recorded::synthetic::{self, RecordOptions};
use xfer::sim::{render, rollout, Env, SimParams, SumoTask, Task};
use xfer::stats::Rate;
use xfer::store::{Location, Store};
use xfer::sweep;

#[derive(Parser)]
#[command(
    name = "xfer",
    version,
    about = "Transfer experiments for RL at unsignalled intersections"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum PolicyName {
    /// Time-to-collision baseline.
    Ttc,
    /// Go at once.
    Go,
    /// Uniformly random actions.
    Random,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum ExecutorName {
    /// Worker processes on this machine.
    Local,
    /// One Slurm job per job (sbatch); checkpoints must be on a shared filesystem.
    Slurm,
}

/// Where the results are stored.
#[derive(clap::Args)]
struct DbArg {
    /// A SQLite file, or a PostgreSQL URL (postgres://user@host:port/db).
    #[arg(long, env = "DATABASE_URL", hide_env_values = true, default_value = "db/xfer.sqlite", value_parser = parse_location)]
    db: Location,
}

fn parse_location(s: &str) -> Result<Location, String> {
    s.parse()
}

/// Where `xfer run` runs its jobs; each flag overrides the spec's `executor` section.
#[derive(clap::Args)]
struct SlurmArgs {
    /// local (default, or the spec's `executor.kind`) or slurm.
    #[arg(long, value_enum)]
    executor: Option<ExecutorName>,
    /// Slurm: --partition.
    #[arg(long)]
    partition: Option<String>,
    /// Slurm: --time, e.g. 4:00:00.
    #[arg(long)]
    time: Option<String>,
    /// Slurm: --cpus-per-task (default 1).
    #[arg(long)]
    cpus_per_job: Option<u32>,
    /// Slurm: --mem, e.g. 2G.
    #[arg(long)]
    mem: Option<String>,
    /// Slurm: --account.
    #[arg(long)]
    account: Option<String>,
    /// Slurm: a further sbatch argument (repeatable), e.g. --sbatch-arg=--qos=long.
    #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
    sbatch_args: Vec<String>,
    /// Slurm: seconds before the time limit at which a job checkpoints and requeues itself (default 300).
    #[arg(long)]
    signal_before: Option<u32>,
    /// Slurm: how many times a job requeues itself at its time limit (default 3).
    #[arg(long)]
    max_requeues: Option<u32>,
    /// Slurm: seconds between status polls (squeue), at least 1 (default 5).
    #[arg(long)]
    poll: Option<f64>,
    /// Seconds without progress after which a job is killed, recorded as stalled and retried
    /// (default: the spec's `executor.stall_timeout`, else 10× the job's expected time between
    /// progress reports, at least 60).
    #[arg(long, value_name = "SECONDS", value_parser = parse_stall_timeout)]
    stall_timeout: Option<f64>,
}

fn parse_stall_timeout(s: &str) -> Result<f64, String> {
    let x: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    xfer::spec::validate::check_stall_timeout(x)
}

impl SlurmArgs {
    /// The executor: the spec's section with these flags over it.
    fn executor(&self, spec: Option<&xfer::exec::SlurmOptions>) -> sweep::Executor {
        let slurm = match self.executor {
            Some(ExecutorName::Slurm) => true,
            Some(ExecutorName::Local) => false,
            None => spec.is_some(),
        };
        if !slurm {
            return sweep::Executor::Local;
        }
        let mut o = spec.cloned().unwrap_or_default();
        let set = |v: &Option<String>, to: &mut Option<String>| {
            if v.is_some() {
                *to = v.clone();
            }
        };
        set(&self.partition, &mut o.partition);
        set(&self.time, &mut o.time);
        set(&self.mem, &mut o.mem);
        set(&self.account, &mut o.account);
        o.cpus = self.cpus_per_job.unwrap_or(o.cpus);
        o.extra.extend(self.sbatch_args.iter().cloned());
        o.signal_s = self.signal_before.unwrap_or(o.signal_s);
        o.max_requeues = self.max_requeues.unwrap_or(o.max_requeues);
        o.poll_s = self.poll.unwrap_or(o.poll_s).max(1.0);
        sweep::Executor::Slurm(o)
    }
}

/// `xfer sim`.
#[derive(clap::Args)]
struct SimArgs {
    /// right, left, left2, forward, challenge, or a recording's intersection .yaml file.
    task: String,
    #[arg(long, value_enum, default_value = "ttc")]
    policy: PolicyName,
    #[arg(long, default_value_t = 100)]
    episodes: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// TTC threshold in seconds.
    #[arg(long, default_value_t = Ttc::DEFAULT_THRESHOLD)]
    ttc_threshold: f64,
    /// Override a simulation parameter, e.g. --set arrival_probability=0.3 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Draw the first decision of episode 0 to this SVG file.
    #[arg(long)]
    render: Option<PathBuf>,
    /// Also write one CSV row per episode to this file: episode, episode_seed, outcome,
    /// decisions, steps, reward, time_to_cross.
    #[arg(long, value_name = "FILE")]
    episodes_csv: Option<PathBuf>,
    /// With --render, on a recording: draw its recorded tracks over the picture, those of
    /// episode 0's time span (`episode`, the default) or of the whole recording (`all`).
    #[arg(long, value_enum, value_name = "SPAN", num_args = 0..=1, default_missing_value = "episode", requires = "render")]
    render_tracks: Option<TrackSpan>,
}

/// Which part of a recording `--render-tracks` draws.
#[derive(Clone, Copy, ValueEnum)]
enum TrackSpan {
    /// Episode 0's time span: from its first decision for `max_steps` steps.
    Episode,
    /// The whole recording.
    All,
}

/// `xfer train`.
#[derive(clap::Args)]
struct TrainArgs {
    /// right, left, left2, forward, challenge, or a recording's intersection .yaml file.
    task: String,
    #[arg(long)]
    iterations: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The run's folder (checkpoints and curve.csv).
    #[arg(long)]
    out: PathBuf,
    /// Start from this checkpoint's weights (fine-tuning).
    #[arg(long)]
    init: Option<PathBuf>,
    #[arg(long, default_value_t = 1000)]
    checkpoint_every: u64,
    /// Evaluate for the learning curve every this many iterations (0: never; default 1000,
    /// or 0 when --dqn eval_at=[…] lists the evaluation points instead).
    #[arg(long)]
    eval_every: Option<u64>,
    #[arg(long, default_value_t = 100)]
    eval_episodes: u64,
    /// Evaluate the learning curve on this task (repeatable; default: the training task, which
    /// must then be listed too to keep it). Other than the training task, recordings only.
    #[arg(long = "curve-on", value_name = "TASK")]
    curve_on: Vec<String>,
    /// Override a simulation parameter (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Override a DQN setting, e.g. --dqn learning_rate=0.001 (repeatable).
    #[arg(long = "dqn", value_name = "KEY=VALUE")]
    dqn: Vec<String>,
}

/// `xfer import`.
#[derive(Subcommand)]
enum ImportSource {
    /// An INTERACTION-dataset intersection: its lanelet2 map (maps/*.osm) and
    /// track files. Without --approach, lists every stop- or yield-controlled
    /// approach and its manoeuvres; with --approach and --out, writes one
    /// intersection file per tracks file, derived from the map.
    Interaction(InteractionArgs),
}

#[derive(clap::Args)]
struct InteractionArgs {
    /// The lanelet2 map, e.g. INTERACTION/maps/DR_USA_Intersection_EP0.osm.
    map: PathBuf,
    /// A tracks file of the same scenario (repeatable), e.g. recorded_trackfiles/DR_USA_Intersection_EP0/vehicle_tracks_000.csv; its pedestrian_tracks_000.csv is taken along when it lies beside it or is given too.
    #[arg(long = "tracks", value_name = "CSV")]
    tracks: Vec<PathBuf>,
    /// The manoeuvre to import: an id from the list (e.g. 1057-left), or left/straight/right when only one approach has it.
    #[arg(long)]
    approach: Option<String>,
    /// Folder for the intersection files (one per tracks file, named after it).
    #[arg(long)]
    out: Option<PathBuf>,
    /// A tracks file to test on (repeatable): imported whole, as NAME.yaml, like --tracks, and the
    /// Section 5 spec evaluates every net trained on a --tracks recording on it too.
    #[arg(long = "test-tracks", value_name = "CSV")]
    test_tracks: Vec<PathBuf>,
    /// Also split each --tracks file in time: NAME-train.yaml replays the first FRACTION of it, NAME-test.yaml the rest.
    #[arg(long, value_name = "FRACTION")]
    split: Option<f64>,
    /// With --split or --test-tracks: also write a spec that runs the paper's Section 5 on every
    /// train recording (the --tracks files, or their first parts) and every test recording.
    #[arg(long, value_name = "YAML")]
    spec: Option<PathBuf>,
    /// Draw each manoeuvre listed (its path, conflict zone and crossing lanes, as `xfer sim --render` draws them) into DIR/<id>.svg.
    #[arg(long, value_name = "DIR")]
    pictures: Option<PathBuf>,
    /// Write tracks that sit far (a median over 10 m) from every lane centreline instead of refusing them.
    #[arg(long)]
    force: bool,
    /// Hand the map to lanelet2 as it is, to diagnose it: no repairs, and the loader's messages as warnings instead of a refusal (lanelet2 may then crash, which xfer reports).
    #[arg(long)]
    unchecked: bool,
}

fn import_cmd(source: ImportSource) -> Result<(), Error> {
    let ImportSource::Interaction(a) = source;
    // Every flag is checked before the map is read.
    if a.out.is_none() {
        let given: Vec<&str> = [
            ("--approach", a.approach.is_some()),
            ("--tracks", !a.tracks.is_empty()),
            ("--test-tracks", !a.test_tracks.is_empty()),
            ("--split", a.split.is_some()),
            ("--spec", a.spec.is_some()),
        ]
        .iter()
        .filter(|(_, on)| *on)
        .map(|(f, _)| *f)
        .collect();
        if !given.is_empty() {
            return Err(xfer::import::ImportError::NeedsOut(given.join(", ")).into());
        }
    }
    if let Some(f) = a.split.filter(|f| !(*f > 0.0 && *f < 1.0)) {
        return Err(xfer::import::ImportError::Split(f).into());
    }
    if a.spec.is_some() && a.split.is_none() && a.test_tracks.is_empty() {
        return Err(xfer::import::ImportError::SpecNeedsSplit.into());
    }
    let map = xfer::import::read_map(&a.map, !a.unchecked)?;
    for r in &map.repairs {
        println!("{r}");
    }
    for w in &map.warnings {
        eprintln!("warning: {w}");
    }
    let candidates = map.candidates();
    if candidates.is_empty() {
        return Err(xfer::import::ImportError::Derive {
            map: a.map.clone(),
            source: xfer::sim::lane_map::LaneMapError::NoApproach,
        }
        .into());
    }
    println!(
        "{}: {} lanelets; the controlled approaches and their manoeuvres:\n",
        a.map.display(),
        map.lanelets.len()
    );
    print!("{}", xfer::import::describe(&candidates));
    if !map.controlled() {
        println!("\nnote: the map has no right-of-way or all-way-stop element, so the approaches come from geometry: each lanelet that enters a junction, stopping where it enters; the ego yields to all crossing traffic there (an uncontrolled junction)");
    } else if candidates
        .iter()
        .any(|c| c.control.contains("no stop line"))
    {
        println!("\nnote: an approach marked `no stop line` yields but has none drawn: the ego stops where it enters the junction");
    }
    if let Some(dir) = &a.pictures {
        println!();
        for (id, drawn) in xfer::import::pictures(&map, &candidates, dir)? {
            match drawn {
                Ok(path) => println!("{id}: {}", path.display()),
                Err(e) => println!(
                    "{id}: cannot be imported: {}",
                    e.to_string().lines().next().unwrap_or_default()
                ),
            }
        }
    }
    let Some(out) = a.out else {
        println!("\nimport one with: xfer import interaction {} --approach {} --tracks TRACKS.csv --out DIR", a.map.display(), candidates[0].id);
        return Ok(());
    };
    let Some(given) = a.approach else {
        return Err(xfer::import::ImportError::NoChoice {
            example: candidates[0].id.clone(),
        }
        .into());
    };
    if a.tracks.is_empty() {
        return Err(xfer::import::ImportError::NoTracks.into());
    }
    let c = map
        .choose(&given)
        .map_err(|source| xfer::import::ImportError::Derive {
            map: a.map.clone(),
            source,
        })?;
    let files = xfer::import::TrackFiles {
        tracks: &a.tracks,
        test: &a.test_tracks,
        split: a.split,
        force: a.force,
    };
    let written = xfer::import::write(&a.map, &map, &c, &files, &out)?;
    if let Some(spec) = &a.spec {
        use xfer::import::Part;
        let of = |p: Part| -> Vec<PathBuf> {
            written
                .iter()
                .filter(|w| w.part == p)
                .map(|w| w.yaml.clone())
                .collect()
        };
        let trains = if a.split.is_some() {
            of(Part::Train)
        } else {
            of(Part::Whole)
        };
        let tests = of(Part::Test);
        let source = format!("{} from {}", c.id, a.map.display());
        let text = xfer::import::section5_spec(spec, &trains, &tests, c.turn, &source);
        std::fs::write(spec, text).map_err(|source| Error::Write {
            path: spec.clone(),
            source,
        })?;
        let names = |v: &[PathBuf]| {
            v.iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "wrote {}: the paper's Section 5, trained on {} and tested on {}",
            spec.display(),
            names(&trains),
            names(&tests)
        );
    }
    for done in written {
        let r = &done.recording;
        let (tracks, rows) = r.replayed();
        println!(
            "\nwrote {}: {} from lanelet {}, {tracks} tracks, {rows} rows, {:.0} s",
            done.yaml.display(),
            c.turn.name(),
            c.approach,
            r.end - r.start
        );
        if done.files.len() > 1 {
            let more: Vec<String> = done.files[1..]
                .iter()
                .map(|f| f.display().to_string())
                .collect();
            println!("  with {}", more.join(", "));
        }
        if !r.masked.is_empty() {
            println!(
                "  masked: {} track(s) on the ego's own approach, left out of the replay (docs/recordings.md, \"Cars on the ego's approach\")",
                r.masked.len()
            );
        }
        println!(
            "  conflict zone: {:.1} m along the path, {} conflicting lanelet(s), {} crossing lane(s)",
            done.derived.zone_end,
            done.derived.conflicting.len(),
            done.derived.file.lanes.len()
        );
        for n in &done.derived.notes {
            println!("  note: {n}");
        }
        let cov = &done.coverage;
        println!(
            "  {} of {} recorded vehicles that enter the conflict zone lie on a crossing lane for the {:.0} s before",
            cov.on_lane,
            cov.entering,
            xfer::sim::coverage::LOOKBACK_S
        );
        if cov.share() < xfer::sim::coverage::WARN_BELOW {
            let missed: Vec<String> = cov
                .missed
                .iter()
                .map(|m| {
                    let from = map
                        .nearest(m.from)
                        .map_or_else(String::new, |l| format!(" from lanelet {l}"));
                    let off = if m.off_by.is_finite() {
                        format!("{:.1} m off", m.off_by)
                    } else {
                        "against every lane near it".into()
                    };
                    format!(
                        "track {} (enters at {:.1} s{from}, ({:.1}, {:.1}); {off})",
                        m.track, m.enters_at, m.from.x, m.from.y
                    )
                })
                .collect();
            eprintln!(
                "warning: {}: the TTC baseline sees {:.0}% of the vehicles that enter the conflict zone (under {:.0}%); missed: {}\n  (see them: xfer sim {} --episodes 0 --render-tracks all --render tracks.svg)",
                done.yaml.display(),
                100.0 * cov.share(),
                100.0 * xfer::sim::coverage::WARN_BELOW,
                missed.join(", "),
                done.yaml.display()
            );
        }
        if let Some((median, p90)) = done.fit {
            println!("  tracks sit {median:.2} m (median; 90%: {p90:.2} m) from the nearest lane centreline");
            if median > xfer::import::FIT_WARNING_M {
                eprintln!(
                    "warning: the tracks of {} sit {median:.1} m from the lane centrelines (median): a wrong projection or the wrong map? \
                     INTERACTION's tracks are in lanelet2's UtmProjector frame with origin lat = lon = 0",
                    done.yaml.display()
                );
            }
        }
        println!("  check it: xfer sim {} --episodes 0 --render scene.svg; baseline: xfer sim {} --policy ttc", done.yaml.display(), done.yaml.display());
    }
    Ok(())
}

/// `xfer record`.
#[derive(clap::Args)]
struct RecordArgs {
    /// The intersection file to write, e.g. recordings/mine/train.yaml (tracks go to train.csv next to it).
    #[arg(long)]
    out: PathBuf,
    /// The SUMO task to record.
    #[arg(long, default_value = "left")]
    task: String,
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Position jitter (standard deviation), m.
    #[arg(long, default_value_t = RecordOptions::default().position_noise)]
    position_noise: f64,
    /// Noise on each velocity component (standard deviation), m/s.
    #[arg(long, default_value_t = RecordOptions::default().speed_noise)]
    speed_noise: f64,
    /// Heading noise (standard deviation), rad.
    #[arg(long, default_value_t = RecordOptions::default().heading_noise)]
    heading_noise: f64,
    /// Probability per track and frame that a dropout starts.
    #[arg(long, default_value_t = RecordOptions::default().dropout_rate)]
    dropout: f64,
    /// Mean dropout length, frames.
    #[arg(long, default_value_t = RecordOptions::default().dropout_frames)]
    dropout_frames: f64,
    /// Write no "safe to go" labels: replay then decides outcomes by geometry.
    #[arg(long)]
    no_labels: bool,
    /// Override a simulation parameter of the SUMO run (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Run a rule-based policy on a task and print outcome rates.
    Sim(SimArgs),
    /// Train a DQN on a task; repeating the command resumes it exactly.
    Train(TrainArgs),
    /// Evaluate a checkpoint greedily on a task.
    Eval {
        checkpoint: PathBuf,
        /// right, left, left2, forward, challenge, or a recording's intersection .yaml file.
        task: String,
        #[arg(long, default_value_t = 100)]
        episodes: u64,
        /// Evaluation seed; the same seed means the same traffic as `xfer sim --seed`.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Write a SYNTHETIC recording (INTERACTION-format tracks and an
    /// intersection file) from a SUMO run, with sensor noise, track dropouts
    /// and position jitter.
    Record(RecordArgs),
    /// Import a recorded intersection from a dataset: the geometry from its map, ready to run.
    #[command(subcommand)]
    Import(ImportSource),
    /// Run an experiment spec; running it again carries on where it stopped.
    Run {
        /// The experiment YAML, e.g. experiments/full.yaml.
        file: PathBuf,
        #[command(flatten)]
        db: DbArg,
        /// Run these seeds instead of the spec's `seeds`, e.g. --seeds 0 or --seeds 0,1; jobs
        /// are content-addressed, so running more seeds later reuses every finished job.
        #[arg(long, value_delimiter = ',', value_name = "SEEDS")]
        seeds: Option<Vec<u64>>,
        /// Parallel workers (default: the spec's, else one per core).
        #[arg(long)]
        workers: Option<usize>,
        #[command(flatten)]
        slurm: SlurmArgs,
        /// Run a plan of more than 10 000 jobs.
        #[arg(long)]
        yes: bool,
    },
    /// Cancel the Slurm jobs of a spec's sweep (scancel); `xfer run` reruns them.
    Cancel {
        file: PathBuf,
        #[command(flatten)]
        db: DbArg,
    },
    /// Show what a spec expands to, what is done, and what would run and why.
    Plan {
        file: PathBuf,
        #[command(flatten)]
        db: DbArg,
        /// Plan these seeds instead of the spec's `seeds` (as `xfer run --seeds`).
        #[arg(long, value_delimiter = ',', value_name = "SEEDS")]
        seeds: Option<Vec<u64>>,
        /// Print the job graph in Graphviz dot instead.
        #[arg(long)]
        dot: bool,
        /// Plan more than 10 000 jobs.
        #[arg(long)]
        yes: bool,
    },
    /// Show the progress of each stage of a spec.
    Status {
        file: PathBuf,
        #[command(flatten)]
        db: DbArg,
    },
    /// Query the results with SQL (read-only).
    Sql {
        query: String,
        #[command(flatten)]
        db: DbArg,
        #[arg(long, conflicts_with = "json")]
        csv: bool,
        #[arg(long)]
        json: bool,
    },
    /// Write the report: HTML page, Markdown summary and figures (SVG, PNG).
    Report {
        #[command(flatten)]
        db: DbArg,
        #[arg(long, default_value = "report")]
        out: PathBuf,
    },
    /// Run one job from its job file, checkpoints/<job id>/job.json (by
    /// hand, or on a cluster); or, with --serve DIR, the jobs DIR/<id>/job.json
    /// whose ids arrive on stdin, one after another (what `xfer run` does in
    /// each worker process).
    #[command(hide = true)]
    Worker {
        #[arg(required_unless_present = "serve", conflicts_with = "serve")]
        file: Option<PathBuf>,
        #[arg(long, value_name = "DIR")]
        serve: Option<PathBuf>,
    },
    /// Internal: reads a lanelet2 map for `xfer import` in a process of its own (JSON on stdout).
    #[command(name = "lanelet2-read", hide = true)]
    Lanelet2Read {
        map: PathBuf,
        #[arg(long)]
        unchecked: bool,
    },
}

fn pct(r: &Rate) -> String {
    format!(
        "{:6.2}%  [{:6.2}%, {:6.2}%]  ({}/{})",
        100.0 * r.estimate,
        100.0 * r.low,
        100.0 * r.high,
        r.successes,
        r.trials
    )
}

fn sim(args: SimArgs) -> Result<(), Error> {
    let SimArgs {
        task,
        policy,
        episodes,
        seed,
        ttc_threshold,
        set,
        render: render_to,
        episodes_csv,
        render_tracks,
    } = args;
    let task = Task::from_cli(&task)?;
    if render_tracks.is_some() && task.sumo().is_some() {
        return Err(UsageError::TracksOfSumoTask {
            task: task.to_string(),
        }
        .into());
    }
    let params = SimParams::default().with_overrides(set.iter().map(String::as_str))?;
    params.validate()?;
    // The tracks to draw, and in what words: read before the recording becomes an `Env`.
    // (every track's line, the span in words, the missed vehicles' lines)
    type Drawn = (Vec<Vec<Vec2>>, String, Vec<Vec<Vec2>>);
    let mut tracks: Option<Drawn> = None;
    let mut env: Box<dyn Env> = match (&task, render_tracks) {
        (Task::Recorded(r), Some(span)) => {
            let mut recorded = xfer::sim::open_recorded(r, params.clone())?;
            recorded.reset(derive_seed(seed, 0))?;
            let t0 = recorded.time();
            let t1 = t0 + params.max_steps as f64 * params.step_length;
            let (t0, t1, span) = match span {
                TrackSpan::Episode => (t0, t1, format!("over episode 0 ({t0:.1} s to {t1:.1} s)")),
                TrackSpan::All => (
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    "over the whole recording".to_owned(),
                ),
            };
            // The vehicles the crossing lanes miss, marked (as `xfer import` counts them).
            let recording = xfer::sim::recording::Recording::load(&r.file)
                .map_err(xfer::sim::SimError::from)?;
            let missed: std::collections::BTreeSet<String> =
                xfer::sim::coverage::coverage(&recording, params.lane_width)
                    .missed
                    .into_iter()
                    .map(|m| m.track)
                    .collect();
            tracks = Some((
                recorded.track_lines(t0, t1),
                span,
                recorded.track_lines_where(t0, t1, |id| missed.contains(id)),
            ));
            Box::new(recorded)
        }
        _ => xfer::sim::open(&task, params.clone())?,
    };
    if let Some(path) = render_to {
        env.reset(derive_seed(seed, 0))?;
        let title = match task.sumo() {
            Some(t) => format!(
                "{task}: {} lane(s) each way, seed {seed}, first decision",
                params.lanes.unwrap_or(t.default_lanes())
            ),
            None => format!("recording {task}: seed {seed}, first decision"),
        };
        let overlay = tracks.as_ref().map(|(lines, span, missed)| render::Tracks {
            lines,
            span,
            missed,
        });
        let text = render::svg(
            &title,
            env.layout(),
            env.scene(),
            params.speed_limit,
            overlay.as_ref(),
        );
        std::fs::write(&path, text).map_err(|source| Error::Write {
            path: path.clone(),
            source,
        })?;
        println!("wrote {}", path.display());
    }
    if episodes == 0 {
        return Ok(());
    }
    let mut policy: Box<dyn Policy> = match policy {
        PolicyName::Ttc => Box::new(Ttc {
            threshold: ttc_threshold,
        }),
        PolicyName::Go => Box::new(Go),
        PolicyName::Random => Box::new(Random {
            rng: Rng::new(derive_seed(seed, u64::MAX)),
        }),
    };
    let mut rows =
        String::from("episode,episode_seed,outcome,decisions,steps,reward,time_to_cross\n");
    let summary = rollout::run_each(env.as_mut(), policy.as_mut(), episodes, seed, |i, e| {
        if episodes_csv.is_some() {
            let time = e.time_to_cross.map(|t| t.to_string()).unwrap_or_default();
            rows += &format!(
                "{i},{},{},{},{},{},{time}\n",
                derive_seed(seed, i),
                e.outcome.name(),
                e.decisions,
                e.steps,
                e.reward
            );
        }
        Ok(())
    })?;
    if let Some(path) = episodes_csv {
        std::fs::write(&path, rows).map_err(|source| Error::Write { path, source })?;
    }
    println!(
        "task {task}, {episodes} episodes, seed {seed}, rates with {}",
        summary.success().method()
    );
    print_summary(&summary);
    Ok(())
}

fn print_summary(summary: &rollout::Summary) {
    println!("  success    {}", pct(&summary.success()));
    println!("  collision  {}", pct(&summary.collision()));
    println!("  timeout    {}", pct(&summary.timeout()));
    match summary.mean_time_to_cross() {
        Some(t) => println!(
            "  mean time to cross  {t:.2} s over {} successes",
            summary.crossing_times.len()
        ),
        None => println!("  mean time to cross  n/a (no successes)"),
    }
    println!(
        "  decisions per episode  {:.2}",
        summary.decisions as f64 / summary.episodes.max(1) as f64
    );
}

impl TrainArgs {
    /// The run these arguments ask for, validated: the same request a
    /// worker builds from a spec's job.
    fn request(self) -> Result<TrainRequest, Error> {
        let task = Task::from_cli(&self.task)?;
        let curve_on = self
            .curve_on
            .iter()
            .map(|t| Task::from_cli(t))
            .collect::<Result<Vec<_>, _>>()?;
        let sim = SimParams::default().with_overrides(self.set.iter().map(String::as_str))?;
        sim.validate()?;
        let config = DqnConfig {
            eval_every: self.eval_every.unwrap_or(1000),
            eval_episodes: self.eval_episodes,
            ..DqnConfig::default()
        };
        let mut config = overrides::apply(config, self.dqn.iter().map(String::as_str))?;
        if !config.eval_at.is_empty() && self.eval_every.is_none() {
            config.eval_every = 0; // eval_at replaces the default schedule
        }
        config.validate()?;
        Ok(TrainRequest {
            task,
            curve_on,
            sim,
            config,
            seed: self.seed,
            iterations: self.iterations,
            out: self.out,
            init: self.init,
            checkpoint_every: self.checkpoint_every,
            extra_checkpoints: Default::default(),
            stop: None,
        })
    }
}

fn train(args: TrainArgs) -> Result<(), Error> {
    let req = args.request()?;
    if !req.config.numerics.environment_is_set() {
        // Portable numerics: pin the instruction sets before libtorch loads.
        use std::os::unix::process::CommandExt;
        let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("xfer"));
        let err = std::process::Command::new(exe)
            .args(std::env::args_os().skip(1))
            .envs(rl::numerics::PORTABLE_ENV)
            .exec();
        return Err(Error::Write {
            path: PathBuf::from("(re-exec with portable numerics)"),
            source: err,
        });
    }
    let (task, seed, iterations) = (req.task.clone(), req.seed, req.iterations);
    rl::train::check_inputs(&req)?;
    // By hand, a damaged checkpoint in --out is the user's to look at: refused (exit 2), not
    // trained past. A sweep's worker remakes its own from the newest that verifies.
    if let Some((_, path)) = rl::train::checkpoints(&req.out)
        .into_iter()
        .rfind(|(it, _)| *it <= req.iterations)
    {
        rl::checkpoint::verify(&path).map_err(rl::train::TrainError::from)?;
    }
    let mut env = xfer::sim::open(&task, req.sim.clone())?;
    let mut progress = TrainProgress::new(format!("{task} seed {seed}"), iterations);
    let result = rl::train::train(&req, env.as_mut(), |e| progress.show(&e));
    progress.finish();
    let t = result?;
    println!(
        "trained {task} for {} iterations ({} decisions); checkpoints in {}",
        t.iteration,
        t.decisions,
        req.out.display()
    );
    let last = t.curve.last().map(|p| p.iteration);
    for p in t.curve.iter().filter(|p| Some(p.iteration) == last) {
        let n = p.episodes.max(1) as f64;
        println!(
            "last evaluation (iteration {}, on {}): success {:.1}% over {} episodes",
            p.iteration,
            p.task,
            100.0 * p.successes as f64 / n,
            p.episodes
        );
    }
    Ok(())
}

fn eval(checkpoint: PathBuf, task: &str, episodes: u64, seed: u64) -> Result<(), Error> {
    let task = Task::from_cli(task)?;
    let (t, hash) = rl::checkpoint::load(&checkpoint).map_err(rl::train::TrainError::from)?;
    let mut env = xfer::sim::open(&task, t.sim.clone())?;
    let summary = rl::dqn::evaluate(&t.net, env.as_mut(), episodes, seed)?;
    println!(
        "checkpoint {} ({} on {}, iteration {}, sha256 {}…)",
        checkpoint.display(),
        t.task,
        t.seed,
        t.iteration,
        &hash[..12]
    );
    println!(
        "greedy on {task}, {episodes} episodes, seed {seed}, rates with {}",
        summary.success().method()
    );
    print_summary(&summary);
    Ok(())
}

fn record_cmd(args: RecordArgs) -> Result<(), Error> {
    let task: SumoTask = args
        .task
        .parse()
        .map_err(xfer::sim::task::TaskError::from)?;
    let params = SimParams::default().with_overrides(args.set.iter().map(String::as_str))?;
    let opts = RecordOptions {
        task,
        seconds: args.seconds,
        seed: args.seed,
        position_noise: args.position_noise,
        speed_noise: args.speed_noise,
        heading_noise: args.heading_noise,
        dropout_rate: args.dropout,
        dropout_frames: args.dropout_frames,
        labels: !args.no_labels,
        ..RecordOptions::default()
    };
    let out = args.out;
    let r = synthetic::record(&opts, params, &out)?;
    println!(
        "wrote SYNTHETIC recording {} and {}",
        r.yaml.display(),
        r.csv.display()
    );
    println!(
        "  {} tracks, {} rows ({} dropped by simulated dropouts)",
        r.tracks, r.rows, r.dropped_rows
    );
    if let Some(f) = r.safe_fraction {
        println!("  safe to go at {:.1}% of the labelled frames", 100.0 * f);
    }
    Ok(())
}

fn run(
    file: &std::path::Path,
    db: &Location,
    seeds: Option<&[u64]>,
    workers: Option<usize>,
    flags: &SlurmArgs,
) -> Result<(), Error> {
    let mut progress = SweepProgress::new();
    let result = sweep::run(
        file,
        db,
        seeds,
        workers,
        flags.stall_timeout,
        |spec| flags.executor(spec),
        |_, o| match o {
            sweep::Observed::Planned(jobs) => progress.plan(jobs),
            sweep::Observed::Reconciled(r) => progress.reconciled(r),
            sweep::Observed::Job(e) => progress.show(e),
        },
    );
    progress.finish();
    let outcome = result.map_err(|e| e.naming_the_database(db))?;
    println!(
        "sweep done: {} job(s) ran; results in {db}",
        outcome.done.len()
    );
    Ok(())
}

fn cancel(file: &std::path::Path, db: &Location) -> Result<(), Error> {
    let ids = sweep::cancel(file, db)?;
    println!(
        "cancelled {} Slurm job(s){}",
        ids.len(),
        if ids.is_empty() {
            String::new()
        } else {
            format!(
                ": {}",
                ids.iter().map(u64::to_string).collect::<Vec<_>>().join(" ")
            )
        }
    );
    Ok(())
}

fn plan(
    file: &std::path::Path,
    db: &Location,
    seeds: Option<&[u64]>,
    dot: bool,
    yes: bool,
) -> Result<(), Error> {
    let planned = sweep::prepare(file, seeds)?;
    sweep::check_size(&planned, yes)?;
    if dot {
        print!("{}", planned.plan.dot());
        return Ok(());
    }
    let store = sweep::open_reconciled(&planned, db)?;
    if let Some((_, r)) = &store {
        if let Some(line) = r.summary() {
            println!("{line}");
        }
        for p in &r.discarded {
            eprintln!(
                "warning: {} failed verification and was moved aside",
                p.display()
            );
        }
    }
    let decisions = planned.decide(store.as_ref().map(|(s, _)| s))?;
    println!(
        "{}: {} stage(s), {} train run(s), {} evaluation(s)",
        planned.spec_file,
        planned.spec.stages.len(),
        planned.plan.runs.len(),
        planned.plan.evals.len()
    );
    for stage in &planned.spec.stages {
        let entries: Vec<_> = planned
            .plan
            .entries
            .iter()
            .filter(|e| e.stage == stage.name)
            .collect();
        let jobs: std::collections::BTreeSet<_> = entries.iter().map(|e| &e.job).collect();
        let shared = jobs
            .iter()
            .filter(|j| planned.plan.entries_of(j).any(|e| e.stage != stage.name))
            .count();
        let note = if shared > 0 {
            format!(" ({shared} served by jobs of other stages)")
        } else {
            String::new()
        };
        let width = planned
            .spec
            .stages
            .iter()
            .map(|s| s.name.len())
            .max()
            .unwrap_or(0)
            .max(12);
        // The product: each axis's size, times the seeds, less what `where` leaves out.
        let product: Vec<String> = stage
            .axes
            .iter()
            .map(|a| format!("{} {}", a.var, a.len()))
            .chain(std::iter::once(format!(
                "seeds {}",
                planned.spec.seeds.len()
            )))
            .collect();
        println!(
            "  {:<width$} {:>4} entries, {:>4} distinct jobs{note}  ({})",
            stage.name,
            entries.len(),
            jobs.len(),
            product.join(" × ")
        );
    }
    let to_run: Vec<_> = decisions
        .iter()
        .filter(|(_, r)| r.is_some())
        .map(|(u, _)| *u)
        .collect();
    let remaining: f64 = to_run
        .iter()
        .map(|u| xfer::plan::cost::unit_s(&planned.plan, *u, 0))
        .sum();
    println!(
        "expected: {} of one worker for what runs ({} for the whole plan from nothing)",
        sweep::hours(remaining),
        sweep::hours(sweep::expected_s(&planned.plan))
    );
    let done = decisions.iter().filter(|(_, r)| r.is_none()).count();
    println!("done: {done}");
    println!("to run: {}", decisions.len() - done);
    for (unit, reason) in &decisions {
        if let Some(r) = reason {
            println!(
                "  {:<48} {} ({r})",
                planned.label(*unit),
                planned.plan.unit_id(*unit)
            );
        }
    }
    Ok(())
}

fn status(file: &std::path::Path, db: &Location) -> Result<(), Error> {
    let planned = sweep::prepare(file, None)?;
    let Some((store, _)) = sweep::open_reconciled(&planned, db)? else {
        return Err(xfer::store::StoreError::Missing(db.display_name()).into());
    };
    let mut stages = store.stage_progress(&planned.spec_file)?;
    let order = |name: &str| {
        planned
            .spec
            .stages
            .iter()
            .position(|s| s.name == name)
            .unwrap_or(usize::MAX)
    };
    stages.sort_by_key(|s| order(&s.stage));
    let t = xfer::store::Table {
        columns: ["stage", "entries", "done", "running", "failed"]
            .map(String::from)
            .to_vec(),
        rows: stages
            .iter()
            .map(|s| {
                vec![
                    Some(s.stage.clone()),
                    Some(s.entries.to_string()),
                    Some(s.done.to_string()),
                    Some(s.running.to_string()),
                    Some(s.failed.to_string()),
                ]
            })
            .collect(),
    };
    print!(
        "{}",
        xfer::store::db::render(&t, xfer::store::db::Format::Text)
    );
    let jobs: std::collections::HashSet<&xfer::plan::JobId> =
        planned.plan.entries.iter().map(|e| &e.job).collect();
    let open: Vec<_> = store
        .open_submissions()?
        .into_iter()
        .filter(|s| jobs.contains(&s.job))
        .collect();
    if !open.is_empty() {
        println!("\nSlurm jobs submitted and not seen to end ({}; `xfer run` reattaches, `xfer cancel` stops them):", open.len());
        for s in open {
            println!(
                "  {:>10}  {}",
                s.slurm_id
                    .map(|i| i.to_string())
                    .unwrap_or_else(|| "?".into()),
                s.name
            );
        }
    }
    Ok(())
}

fn sql(query: &str, db: &Location, csv: bool, json: bool) -> Result<(), Error> {
    let store = Store::open_reader(db)?;
    let t = store.query_read_only(query)?;
    let format = if csv {
        xfer::store::db::Format::Csv
    } else if json {
        xfer::store::db::Format::Json
    } else {
        xfer::store::db::Format::Text
    };
    print!("{}", xfer::store::db::render(&t, format));
    Ok(())
}

fn report(db: &Location, out: &std::path::Path) -> Result<(), Error> {
    let w = xfer::report::page::write(db, out)?;
    println!(
        "wrote {} and {} ({} figure files)",
        w.html.display(),
        w.markdown.display(),
        w.figures.len()
    );
    for m in &w.missing {
        println!("  not in this database: {m}");
    }
    Ok(())
}

/// Whether this build is `xfer-engine` (cargo names the binary at compile time).
const ENGINE: bool = is_engine(env!("CARGO_BIN_NAME").as_bytes());

const fn is_engine(name: &[u8]) -> bool {
    let want = b"xfer-engine";
    if name.len() != want.len() {
        return false;
    }
    let mut i = 0;
    while i < want.len() {
        if name[i] != want[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// Runs `f` in `xfer-engine`; in `xfer`, becomes `xfer-engine` with the
/// same arguments instead (`ENGINE` is a constant, so `xfer` holds no call
/// to `f` and links none of what it needs).
fn in_engine(f: impl FnOnce() -> Result<(), Error>) -> Result<(), Error> {
    if ENGINE {
        return f();
    }
    use std::os::unix::process::CommandExt;
    let engine = std::env::current_exe()
        .unwrap_or_else(|_| PathBuf::from("xfer"))
        .with_file_name("xfer-engine");
    let e = std::process::Command::new(&engine)
        .args(std::env::args_os().skip(1))
        .exec();
    eprintln!(
        "error: cannot start {}: {e}\n  (hint: it is built beside xfer: `cargo build --release --bins`, or run ./xfer, which builds both)",
        engine.display()
    );
    quick_exit(xfer::exit::FAILED)
}

pub(crate) fn main() {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Worker { .. }) {
        // A closed stdout (`xfer plan … | head`) ends the process quietly, as
        // for any Unix filter, instead of a panic in println!. A worker keeps
        // ignoring SIGPIPE: its journal, not its stdout, carries its results.
        // SAFETY: setting a signal's disposition before any thread starts.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let result = match cli.command {
        Command::Sim(args) => in_engine(|| sim(args)),
        Command::Train(args) => in_engine(|| train(args)),
        Command::Eval {
            checkpoint,
            task,
            episodes,
            seed,
        } => in_engine(|| eval(checkpoint, &task, episodes, seed)),
        Command::Record(args) => in_engine(|| record_cmd(args)),
        Command::Import(source) => import_cmd(source),
        Command::Run {
            file,
            db,
            seeds,
            workers,
            slurm,
            yes,
        } => sweep::prepare(&file, seeds.as_deref())
            .and_then(|p| sweep::check_size(&p, yes))
            .map_err(Error::from)
            .and_then(|()| run(&file, &db.db, seeds.as_deref(), workers, &slurm)),
        Command::Cancel { file, db } => cancel(&file, &db.db),
        Command::Plan {
            file,
            db,
            seeds,
            dot,
            yes,
        } => plan(&file, &db.db, seeds.as_deref(), dot, yes),
        Command::Status { file, db } => status(&file, &db.db),
        Command::Sql {
            query,
            db,
            csv,
            json,
        } => sql(&query, &db.db, csv, json),
        Command::Report { db, out } => report(&db.db, &out),
        Command::Worker { file, serve } => in_engine(|| {
            quick_exit(match (file, serve) {
                (_, Some(root)) => xfer::worker::serve(&root),
                (Some(file), None) => xfer::worker::main(&file),
                (None, None) => unreachable!("clap requires FILE or --serve"),
            })
        }),
        Command::Lanelet2Read { map, unchecked } => {
            quick_exit(xfer::import::child_main(&map, !unchecked))
        }
    };
    match result {
        Ok(()) => quick_exit(0),
        Err(e) => {
            eprintln!("{}", e.report());
            quick_exit(e.exit_code())
        }
    }
}

/// Ends the process once a command is done and everything it opened has been
/// dropped (files closed, journals synced, the store's connections closed),
/// without running libtorch's and SUMO's C++ static destructors, which write
/// nothing and take about 75 ms of every process (a sweep starts one per
/// job). C's buffered streams, which SUMO's messages go through, are flushed
/// first.
fn quick_exit(code: i32) -> ! {
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    // SAFETY: fflush(NULL) flushes every C stream; _exit ends the process
    // with no further code run in it. No Rust value is left to drop.
    unsafe {
        libc::fflush(std::ptr::null_mut());
        libc::_exit(code)
    }
}
