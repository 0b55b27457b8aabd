//! The `xfer` command line: parsing, dispatch, and printing errors.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use xfer::error::Error;
use xfer::report::stats::Rate;
use xfer::rng::{derive_seed, Rng};
use xfer::sim::policy::{Go, Policy, Random, Ttc};
use xfer::sim::{render, rollout, Env, Intersection, SimParams, Task};

#[derive(Parser)]
#[command(name = "xfer", version, about = "Transfer experiments for RL at unsignalled intersections")]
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

#[derive(Subcommand)]
enum Command {
    /// Run a rule-based policy on a task and print outcome rates.
    Sim {
        /// right, left, left2, forward or challenge.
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
    },
    /// Run an experiment spec (not built yet).
    Run {
        /// The experiment YAML, e.g. experiments/full.yaml.
        file: PathBuf,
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

#[allow(clippy::too_many_arguments)]
fn sim(
    task: &str,
    policy: PolicyName,
    episodes: u64,
    seed: u64,
    ttc_threshold: f64,
    set: &[String],
    render_to: Option<PathBuf>,
) -> Result<(), Error> {
    let task: Task = task.parse()?;
    let params = SimParams::default().with_overrides(set.iter().map(String::as_str))?;
    params.validate()?;
    let mut env = Intersection::new(task, params.clone())?;
    if let Some(path) = render_to {
        env.reset(derive_seed(seed, 0))?;
        let title = format!("{task}: {} lane(s) each way, seed {seed}, first decision", params.lanes.unwrap_or(task.default_lanes()));
        let text = render::svg(&title, env.layout(), env.scene(), params.speed_limit);
        std::fs::write(&path, text).map_err(|source| Error::Write { path: path.clone(), source })?;
        println!("wrote {}", path.display());
    }
    if episodes == 0 {
        return Ok(());
    }
    let mut policy: Box<dyn Policy> = match policy {
        PolicyName::Ttc => Box::new(Ttc { threshold: ttc_threshold }),
        PolicyName::Go => Box::new(Go),
        PolicyName::Random => Box::new(Random { rng: Rng::new(derive_seed(seed, u64::MAX)) }),
    };
    let summary = rollout::run(&mut env, policy.as_mut(), episodes, seed)?;
    println!("task {task}, {episodes} episodes, seed {seed}, rates with 95% Wilson intervals");
    println!("  success    {}", pct(&summary.success()));
    println!("  collision  {}", pct(&summary.collision()));
    println!("  timeout    {}", pct(&summary.timeout()));
    match summary.mean_time_to_cross() {
        Some(t) => println!("  mean time to cross  {t:.2} s over {} successes", summary.crossing_times.len()),
        None => println!("  mean time to cross  n/a (no successes)"),
    }
    println!("  decisions per episode  {:.2}", summary.decisions as f64 / episodes as f64);
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim { task, policy, episodes, seed, ttc_threshold, set, render } => {
            sim(&task, policy, episodes, seed, ttc_threshold, &set, render)
        }
        Command::Run { .. } => Err(Error::NotYet {
            command: "xfer run",
            hint: "the orchestrator is still being built; `xfer sim TASK` runs the tasks today",
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}", e.report());
            ExitCode::from(e.exit_code() as u8)
        }
    }
}
