//! `xfer_gym._xfer`: the Python extension module under the Gymnasium
//! environments of `xfer_gym` (python/xfer_gym/envs.py). One `Simulator` is
//! one task's `Env` from the xfer-sim crate, the same code `xfer sim` and
//! every training run play: its observations, rewards, outcomes, step cap and
//! traffic are xfer's, and so are the rule-based policies (`policy_action`).
//! Python errors never cross this boundary unconverted: xfer's own errors
//! become `ValueError` (bad input: the task, a setting) or `RuntimeError`
//! (the simulation failed), with xfer's message and cause chain.
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use xfer_core::rng::derive_seed as core_derive_seed;
use xfer_sim::observation::{speed_channel_max, Grid, CHANNELS, COLS, ROWS};
use xfer_sim::policy::{Go, Policy, Ttc};
use xfer_sim::recorded::intersection::fastest_speed as recorded_fastest_speed;
use xfer_sim::sumo::python;
use xfer_sim::sumo::traffic::fastest_speed as sumo_fastest_speed;
use xfer_sim::{render, Action, Env, SimError, SimParams, Task};

/// Whether a SUMO simulation is running in this process (libsumo holds one
/// per process): a second one would wait for the first forever.
static SUMO_RUNNING: AtomicBool = AtomicBool::new(false);

/// An error with its cause chain, one cause per line, as the `xfer` binary
/// prints it.
fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let line = c.to_string();
        if !text.contains(&line) {
            text += &format!("\n  caused by: {line}");
        }
        cause = c.source();
    }
    text
}

fn sim_error(e: SimError) -> PyErr {
    if e.is_bad_input() {
        PyValueError::new_err(chain(&e))
    } else {
        PyRuntimeError::new_err(chain(&e))
    }
}

fn env_error(e: xfer_sim::EnvError) -> PyErr {
    PyRuntimeError::new_err(chain(&e))
}

/// One task's environment. SUMO starts at the first `reset`, not here, so
/// that making an environment only to read its spaces (as Gymnasium's
/// `AsyncVectorEnv` does in the parent process) starts no simulation.
#[pyclass(unsendable, module = "xfer_gym._xfer")]
struct Simulator {
    task: Task,
    params: SimParams,
    /// The bound on the speed channel (`speed_max`).
    speed_max: f32,
    env: Option<Box<dyn Env>>,
    /// Whether `env` holds this process's SUMO simulation.
    holds_sumo: bool,
    finished: bool,
}

impl Simulator {
    fn env(&self) -> PyResult<&dyn Env> {
        self.env
            .as_deref()
            .ok_or_else(|| PyRuntimeError::new_err("no episode yet\n  (hint: call reset first)"))
    }
}

/// A grid in the Gymnasium layout, rows × columns × channels (xfer's own is
/// channel-major), as the bytes of little-endian float32s.
fn grid_bytes<'py>(py: Python<'py>, grid: &Grid) -> Bound<'py, PyBytes> {
    let mut out = Vec::with_capacity(ROWS * COLS * CHANNELS * 4);
    for row in 0..ROWS {
        for col in 0..COLS {
            for channel in 0..CHANNELS {
                out.extend_from_slice(&grid.at(channel, row, col).to_le_bytes());
            }
        }
    }
    PyBytes::new(py, &out)
}

#[pymethods]
impl Simulator {
    /// `task`: right, left, left2, forward, challenge, or a recording's
    /// intersection file. `overrides`: `KEY=VALUE` settings, as `xfer sim
    /// --set` takes them, checked here.
    #[new]
    fn new(task: &str, overrides: Vec<String>) -> PyResult<Simulator> {
        let (task, recording) =
            Task::from_cli_loaded(task).map_err(|e| PyValueError::new_err(chain(&e)))?;
        let params = SimParams::default()
            .with_overrides(overrides.iter().map(String::as_str))
            .map_err(|e| PyValueError::new_err(chain(&e)))?;
        params
            .validate()
            .map_err(|e| PyValueError::new_err(chain(&e)))?;
        let fastest = match &recording {
            Some(r) => recorded_fastest_speed(r),
            None => sumo_fastest_speed(&params),
        };
        Ok(Simulator {
            task,
            speed_max: speed_channel_max(fastest, params.speed_limit),
            params,
            env: None,
            holds_sumo: false,
            finished: true,
        })
    }

    /// Starts the episode whose traffic comes from `episode_seed` and returns
    /// its first observation.
    fn reset<'py>(&mut self, py: Python<'py>, episode_seed: u64) -> PyResult<Bound<'py, PyBytes>> {
        if self.env.is_none() {
            let sumo = self.task.sumo().is_some();
            if sumo && SUMO_RUNNING.swap(true, Ordering::SeqCst) {
                return Err(PyRuntimeError::new_err(
                    "another xfer SUMO environment is running in this process, and libsumo runs \
                     one simulation per process\n  (hint: close the other one first, or run each \
                     environment in its own process: gymnasium.vector.AsyncVectorEnv)",
                ));
            }
            match xfer_sim::open(&self.task, self.params.clone()) {
                Ok(env) => {
                    self.env = Some(env);
                    self.holds_sumo = sumo;
                }
                Err(e) => {
                    if sumo {
                        SUMO_RUNNING.store(false, Ordering::SeqCst);
                    }
                    return Err(sim_error(e));
                }
            }
        }
        let env = self.env.as_mut().expect("opened above");
        let grid = env.reset(episode_seed).map_err(env_error)?;
        self.finished = false;
        Ok(grid_bytes(py, &grid))
    }

    /// Plays decision `action` (0 go, 1 wait 1 step, 2 wait 2, 3 wait 4, 4
    /// wait 8): the next observation, the reward over the steps it took, the
    /// outcome if the episode ended (`success`, `collision`, `timeout`), and
    /// the SUMO steps it took.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyBytes>, f64, Option<&'static str>, u32)> {
        let a = usize::try_from(action)
            .ok()
            .and_then(Action::from_index)
            .ok_or_else(|| {
                PyValueError::new_err(format!(
                    "action {action} is not one of the five\n  (hint: 0 go, 1 wait 1 step, \
                     2 wait 2, 3 wait 4, 4 wait 8)"
                ))
            })?;
        let env = self
            .env
            .as_mut()
            .ok_or_else(|| PyRuntimeError::new_err("no episode yet\n  (hint: call reset first)"))?;
        if self.finished {
            return Err(PyRuntimeError::new_err(
                "step called on a finished episode\n  (hint: call reset first)",
            ));
        }
        let step = env.step(a).map_err(env_error)?;
        self.finished = step.outcome.is_some();
        Ok((
            grid_bytes(py, &step.obs),
            step.reward,
            step.outcome.map(|o| o.name()),
            step.steps,
        ))
    }

    /// The action index xfer's rule-based policy `name` (`ttc` or `go`)
    /// takes at the current decision, from the same ground truth `xfer sim
    /// --policy NAME` reads. `threshold`: the TTC margin, s (default 0.25).
    #[pyo3(signature = (name, threshold = None))]
    fn policy_action(&self, name: &str, threshold: Option<f64>) -> PyResult<usize> {
        let env = self.env()?;
        let mut policy: Box<dyn Policy> = match name {
            "ttc" => Box::new(Ttc {
                threshold: threshold.unwrap_or(Ttc::DEFAULT_THRESHOLD),
            }),
            "go" => Box::new(Go),
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown policy `{other}`\n  (hint: ttc or go)"
                )))
            }
        };
        // The grid is not read by these policies; an empty one stands in.
        let grid = Grid::from_cars(&[], self.params.speed_limit);
        let action = policy.act(&grid, env.scene(), env.layout());
        Ok(action
            .index()
            .expect("the rule-based policies take one of the five actions"))
    }

    /// Seconds from *go* to clearing the junction, once an episode succeeded.
    fn time_to_cross(&self) -> Option<f64> {
        self.env.as_deref().and_then(|e| e.time_to_cross())
    }

    /// SUMO steps elapsed in the current episode.
    fn episode_steps(&self) -> PyResult<u32> {
        Ok(self.env()?.scene().step)
    }

    /// On a recording: which independent stretch of traffic the current
    /// episode replays (`None` on the SUMO tasks).
    fn traffic_block(&self) -> PyResult<Option<u64>> {
        Ok(self.env()?.traffic_block())
    }

    /// The current decision drawn in the ego frame, as SVG text (what `xfer
    /// sim --render` writes).
    fn render_svg(&self, title: &str) -> PyResult<String> {
        let env = self.env()?;
        Ok(render::svg(
            title,
            env.layout(),
            env.scene(),
            self.params.speed_limit,
            None,
        ))
    }

    /// The task's name as xfer prints it.
    #[getter]
    fn task(&self) -> String {
        self.task.to_string()
    }

    /// Whether the task is one of the five SUMO tasks (not a recording).
    #[getter]
    fn is_sumo(&self) -> bool {
        self.task.sumo().is_some()
    }

    /// The standard deviation of the traffic's desired-speed factor, which
    /// is clipped to 1 ± 2 of it: the fastest a SUMO car drives, over the
    /// speed limit, is 1 + 2 · this.
    #[getter]
    fn speed_dev(&self) -> f64 {
        self.params.speed_dev
    }

    /// The largest value the observation's speed channel takes: the fastest
    /// car's speed over the speed limit, rounded up to the next float32. On
    /// a SUMO task the fastest car is the traffic's fastest desired speed,
    /// (1 + 2 · `speed_dev`) times the limit, with 1% slack for SUMO's
    /// rounding; on a recording, its fastest replayed sample.
    #[getter]
    fn speed_max(&self) -> f64 {
        f64::from(self.speed_max)
    }

    /// The episode cap, SUMO steps.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.params.max_steps
    }

    /// Seconds per SUMO step.
    #[getter]
    fn step_length(&self) -> f64 {
        self.params.step_length
    }

    /// The reward of each outcome and of each step, as set.
    #[getter]
    fn rewards(&self) -> (f64, f64, f64, f64) {
        let p = &self.params;
        (
            p.reward_success,
            p.reward_collision,
            p.reward_timeout,
            p.reward_step,
        )
    }

    /// Ends the simulation (this process may then start another).
    fn close(&mut self) {
        self.env = None;
        if std::mem::take(&mut self.holds_sumo) {
            SUMO_RUNNING.store(false, Ordering::SeqCst);
        }
        self.finished = true;
    }
}

impl Drop for Simulator {
    fn drop(&mut self) {
        self.close();
    }
}

/// The traffic seed of episode `episode` under base seed `seed`: episode `i`
/// of `xfer sim --seed S` meets the traffic of `derive_seed(S, i)`.
#[pyfunction]
fn derive_seed(seed: u64, episode: u64) -> u64 {
    core_derive_seed(seed, episode)
}

#[pymodule]
fn _xfer(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    // libsumo and SUMO's netconvert come from the importing interpreter's
    // environment: the site-packages directory its `sumo` package is in.
    let spec = py
        .import("importlib.util")?
        .call_method1("find_spec", ("sumo",))?;
    if !spec.is_none() {
        let origin: Option<String> = spec.getattr("origin")?.extract()?;
        if let Some(site) = origin
            .map(PathBuf::from)
            .and_then(|p| p.parent()?.parent().map(PathBuf::from))
        {
            python::use_host_site_packages(site);
        }
    }
    m.add_class::<Simulator>()?;
    m.add_function(wrap_pyfunction!(derive_seed, m)?)?;
    m.add("ROWS", ROWS)?;
    m.add("COLS", COLS)?;
    m.add("CHANNELS", CHANNELS)?;
    Ok(())
}
