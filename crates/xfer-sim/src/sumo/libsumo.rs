//! The libsumo connection through pyo3: one simulation per process, held by
//! a process-wide lock, with Python errors turned into `SumoError` right at
//! each call. Calls go to the SWIG functions of `_libsumo` directly, looked
//! up once, to keep the per-call cost to a few hundred nanoseconds.
use std::sync::{Mutex, MutexGuard};

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use super::python;

/// A failed libsumo call.
#[derive(Debug, thiserror::Error)]
#[error("libsumo call `{call}` failed: {message}")]
pub struct SumoError {
    pub call: &'static str,
    pub message: String,
}

/// libsumo variable ids (TraCI constants) used in subscriptions.
const VAR_SPEED: i32 = 0x40;
const VAR_POSITION: i32 = 0x42;
const VAR_ANGLE: i32 = 0x43;
const CMD_GET_VEHICLE_VARIABLE: i32 = 0xa4;

/// One vehicle as SUMO reports it: front-bumper position, speed, and angle in
/// SUMO's convention (degrees clockwise from north).
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleState {
    pub id: String,
    pub x: f64,
    pub y: f64,
    pub speed: f64,
    pub angle_deg: f64,
}

static SIMULATION: Mutex<bool> = Mutex::new(false);

/// The process's libsumo simulation. Only one exists at a time; a second
/// `Sumo::open` in the same process waits for the first to be dropped.
pub struct Sumo {
    /// `true` once libsumo has been started in this process.
    _held: MutexGuard<'static, bool>,
    f: Funcs,
}

/// The `_libsumo` functions used, looked up once.
struct Funcs {
    step: Py<PyAny>,
    load: Py<PyAny>,
    save_state: Py<PyAny>,
    load_state: Py<PyAny>,
    colliding: Py<PyAny>,
    vehicle_add: Py<PyAny>,
    set_speed: Py<PyAny>,
    set_speed_mode: Py<PyAny>,
    set_speed_factor: Py<PyAny>,
    distance: Py<PyAny>,
    subscribe_context: Py<PyAny>,
    context_results: Py<PyAny>,
    lane_shape: Py<PyAny>,
    lane_length: Py<PyAny>,
    lane_links: Py<PyAny>,
    vehicle_ids: Py<PyAny>,
    loaded_ids: Py<PyAny>,
    remove: Py<PyAny>,
    lane_max_speed: Py<PyAny>,
    junction_shape: Py<PyAny>,
    time: Py<PyAny>,
}

fn err(call: &'static str) -> impl Fn(PyErr) -> SumoError {
    move |e| SumoError {
        call,
        message: e.to_string(),
    }
}

impl Sumo {
    /// Starts (first time in the process) or reloads libsumo with `args`
    /// (SUMO command-line options, without the program name).
    pub fn open(args: &[String]) -> Result<Sumo, SumoError> {
        let mut held = SIMULATION
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let f = Python::attach(|py| -> PyResult<Funcs> {
            let raw = python::import_libsumo(py)?;
            let get = |name: &str| -> PyResult<Py<PyAny>> { Ok(raw.getattr(name)?.unbind()) };
            if !*held {
                let mut cmd = vec!["sumo".to_owned()];
                cmd.extend_from_slice(args);
                // What `libsumo.start(cmd)` calls.
                raw.getattr("simulation_start")?
                    .call1((PyList::new(py, &cmd)?,))?;
            } else {
                raw.getattr("simulation_load")?
                    .call1((PyList::new(py, args)?,))?;
            }
            Ok(Funcs {
                step: get("simulation_step")?,
                load: get("simulation_load")?,
                save_state: get("simulation_saveState")?,
                load_state: get("simulation_loadState")?,
                colliding: get("simulation_getCollidingVehiclesIDList")?,
                vehicle_add: get("vehicle_add")?,
                set_speed: get("vehicle_setSpeed")?,
                set_speed_mode: get("vehicle_setSpeedMode")?,
                set_speed_factor: get("vehicle_setSpeedFactor")?,
                distance: get("vehicle_getDistance")?,
                subscribe_context: get("junction_subscribeContext")?,
                context_results: get("junction_getContextSubscriptionResults")?,
                lane_shape: get("lane_getShape")?,
                lane_length: get("lane_getLength")?,
                lane_links: get("lane_getLinks")?,
                vehicle_ids: get("vehicle_getIDList")?,
                loaded_ids: get("vehicle_getLoadedIDList")?,
                remove: get("vehicle_remove")?,
                lane_max_speed: get("lane_getMaxSpeed")?,
                junction_shape: get("junction_getShape")?,
                time: get("simulation_getTime")?,
            })
        })
        .map_err(err("simulation.start"))?;
        *held = true;
        Ok(Sumo { _held: held, f })
    }

    /// Reloads the simulation with new options (new network or seed).
    pub fn reload(&mut self, args: &[String]) -> Result<(), SumoError> {
        Python::attach(|py| self.f.load.call1(py, (PyList::new(py, args)?,)).map(drop))
            .map_err(err("simulation.load"))
    }

    /// Advances one step.
    pub fn step(&mut self) -> Result<(), SumoError> {
        Python::attach(|py| self.f.step.call1(py, (0.0,)).map(drop)).map_err(err("simulation.step"))
    }

    /// Saves the full simulation state (RNGs included when started with
    /// `--save-state.rng true`).
    pub fn save_state(&mut self, path: &str) -> Result<(), SumoError> {
        Python::attach(|py| self.f.save_state.call1(py, (path,)).map(drop))
            .map_err(err("simulation.saveState"))
    }

    /// Restores a state saved by `save_state`.
    pub fn load_state(&mut self, path: &str) -> Result<(), SumoError> {
        Python::attach(|py| self.f.load_state.call1(py, (path,)).map(drop))
            .map_err(err("simulation.loadState"))
    }

    /// Whether `id` took part in a collision in the last step.
    pub fn collided(&mut self, id: &str) -> Result<bool, SumoError> {
        Python::attach(|py| -> PyResult<bool> {
            let ids = self.f.colliding.call0(py)?;
            let ids = ids.bind(py);
            if ids.len()? == 0 {
                return Ok(false);
            }
            ids.contains(id)
        })
        .map_err(err("simulation.getCollidingVehiclesIDList"))
    }

    /// Adds a vehicle, inserted at the next step.
    #[allow(clippy::too_many_arguments)]
    pub fn add_vehicle(
        &mut self,
        id: &str,
        route: &str,
        vtype: &str,
        depart_lane: u32,
        depart_pos: &str,
        depart_speed: &str,
    ) -> Result<(), SumoError> {
        Python::attach(|py| {
            let args = PyTuple::new(
                py,
                [
                    id.to_owned(),
                    route.to_owned(),
                    vtype.to_owned(),
                    "now".to_owned(),
                    depart_lane.to_string(),
                    depart_pos.to_owned(),
                    depart_speed.to_owned(),
                ],
            )?;
            self.f.vehicle_add.call1(py, args).map(drop)
        })
        .map_err(err("vehicle.add"))
    }

    /// Sets a vehicle's speed for the next step (-1 hands control back).
    pub fn set_speed(&mut self, id: &str, speed: f64) -> Result<(), SumoError> {
        Python::attach(|py| self.f.set_speed.call1(py, (id, speed)).map(drop))
            .map_err(err("vehicle.setSpeed"))
    }

    /// Removes a vehicle; `Ok(false)` when it was not there.
    pub fn remove(&mut self, id: &str) -> Result<bool, SumoError> {
        Python::attach(|py| match self.f.remove.call1(py, (id, 2)) {
            Ok(_) => Ok(true),
            Err(e) if e.to_string().contains("is not known") => Ok(false),
            Err(e) => Err(e),
        })
        .map_err(err("vehicle.remove"))
    }

    /// A lane's speed limit, m/s.
    pub fn lane_max_speed(&mut self, lane: &str) -> Result<f64, SumoError> {
        Python::attach(|py| self.f.lane_max_speed.call1(py, (lane,))?.extract::<f64>(py))
            .map_err(err("lane.getMaxSpeed"))
    }

    /// Sets a vehicle's speed mode bitset (0: no checks at all).
    pub fn set_speed_mode(&mut self, id: &str, mode: i32) -> Result<(), SumoError> {
        Python::attach(|py| self.f.set_speed_mode.call1(py, (id, mode)).map(drop))
            .map_err(err("vehicle.setSpeedMode"))
    }

    /// Sets a vehicle's desired-speed factor.
    pub fn set_speed_factor(&mut self, id: &str, factor: f64) -> Result<(), SumoError> {
        Python::attach(|py| self.f.set_speed_factor.call1(py, (id, factor)).map(drop))
            .map_err(err("vehicle.setSpeedFactor"))
    }

    /// Distance a vehicle has driven since insertion, m.
    pub fn distance(&mut self, id: &str) -> Result<f64, SumoError> {
        Python::attach(|py| self.f.distance.call1(py, (id,))?.extract::<f64>(py))
            .map_err(err("vehicle.getDistance"))
    }

    /// IDs of the vehicles in the network.
    pub fn vehicle_ids(&mut self) -> Result<Vec<String>, SumoError> {
        Python::attach(|py| self.f.vehicle_ids.call0(py)?.extract::<Vec<String>>(py))
            .map_err(err("vehicle.getIDList"))
    }

    /// IDs of every vehicle SUMO knows: those in the network and those added
    /// but still waiting to be inserted. Exactly the vehicles that calls by
    /// id (`set_speed_factor`, `remove`) accept; asking first is much cheaper
    /// than the exception libsumo raises for a vehicle that has left.
    pub fn loaded_vehicle_ids(&mut self) -> Result<Vec<String>, SumoError> {
        Python::attach(|py| self.f.loaded_ids.call0(py)?.extract::<Vec<String>>(py))
            .map_err(err("vehicle.getLoadedIDList"))
    }

    /// Simulation time, s.
    pub fn time(&mut self) -> Result<f64, SumoError> {
        Python::attach(|py| self.f.time.call0(py)?.extract::<f64>(py))
            .map_err(err("simulation.getTime"))
    }

    /// Position, speed and angle of every vehicle within `range` metres of
    /// `junction`, sorted by id. Uses a one-shot context subscription that
    /// expires at `expires` (simulation seconds): libsumo answers it at once
    /// and SUMO never evaluates it again, so steps without an observation
    /// pay nothing for it.
    pub fn vehicles_near(
        &mut self,
        junction: &str,
        range: f64,
        now: f64,
        expires: f64,
    ) -> Result<Vec<VehicleState>, SumoError> {
        Python::attach(|py| -> PyResult<Vec<VehicleState>> {
            let vars = PyList::new(py, [VAR_POSITION, VAR_SPEED, VAR_ANGLE])?;
            self.f.subscribe_context.call1(
                py,
                (
                    junction,
                    CMD_GET_VEHICLE_VARIABLE,
                    range,
                    vars,
                    now,
                    expires,
                ),
            )?;
            let res = self.f.context_results.call1(py, (junction,))?;
            let res = res.bind(py).cast::<PyDict>()?.clone();
            let mut out = Vec::with_capacity(res.len());
            for (k, v) in res.iter() {
                let vars = v.cast::<PyDict>()?;
                let pos = vars
                    .get_item(VAR_POSITION)?
                    .map(|p| p.extract::<(f64, f64)>())
                    .transpose()?;
                let speed = vars
                    .get_item(VAR_SPEED)?
                    .map(|s| s.extract::<f64>())
                    .transpose()?;
                let angle = vars
                    .get_item(VAR_ANGLE)?
                    .map(|a| a.extract::<f64>())
                    .transpose()?;
                if let (Some((x, y)), Some(speed), Some(angle_deg)) = (pos, speed, angle) {
                    out.push(VehicleState {
                        id: k.extract()?,
                        x,
                        y,
                        speed,
                        angle_deg,
                    });
                }
            }
            out.sort_by(|a, b| a.id.cmp(&b.id));
            Ok(out)
        })
        .map_err(err("junction.subscribeContext"))
    }

    /// A lane's centre line.
    pub fn lane_shape(&mut self, lane: &str) -> Result<Vec<(f64, f64)>, SumoError> {
        Python::attach(|py| {
            self.f
                .lane_shape
                .call1(py, (lane,))?
                .extract::<Vec<(f64, f64)>>(py)
        })
        .map_err(err("lane.getShape"))
    }

    /// A junction's outline.
    pub fn junction_shape(&mut self, junction: &str) -> Result<Vec<(f64, f64)>, SumoError> {
        Python::attach(|py| {
            self.f
                .junction_shape
                .call1(py, (junction,))?
                .extract::<Vec<(f64, f64)>>(py)
        })
        .map_err(err("junction.getShape"))
    }

    /// A lane's length, m.
    pub fn lane_length(&mut self, lane: &str) -> Result<f64, SumoError> {
        Python::attach(|py| self.f.lane_length.call1(py, (lane,))?.extract::<f64>(py))
            .map_err(err("lane.getLength"))
    }

    /// The internal (junction) lane that connects `from_lane` to `to_lane`.
    pub fn via_lane(&mut self, from_lane: &str, to_lane: &str) -> Result<String, SumoError> {
        Python::attach(|py| -> PyResult<String> {
            let links = self.f.lane_links.call1(py, (from_lane,))?;
            for link in links.bind(py).try_iter()? {
                let link = link?;
                let target: String = link.get_item(0)?.extract()?;
                if target == to_lane {
                    return link.get_item(4)?.extract();
                }
            }
            Err(pyo3::exceptions::PyLookupError::new_err(format!(
                "no link from {from_lane} to {to_lane}"
            )))
        })
        .map_err(err("lane.getLinks"))
    }
}
