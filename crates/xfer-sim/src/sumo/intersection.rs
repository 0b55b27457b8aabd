//! The five SUMO intersection tasks as an `Env`: one episode is traffic laid
//! out from its seed, the ego waiting at the stop line, decisions of *go* or
//! *wait k*, and once it goes a fixed acceleration profile along its path,
//! ignoring right of way, until success, collision (SUMO's junction
//! collision check, physical contact only) or the step cap.
//!
//! Episodes do not reload SUMO: the previous episode's vehicles are removed
//! and the new traffic is added, which costs microseconds instead of the
//! ~2 ms of `loadState`. Because SUMO's IDM draws no random numbers and all
//! traffic randomness comes from `traffic` with the episode's own RNG, an
//! episode depends on its seed alone, not on what ran before it.
use super::libsumo::{Sumo, SumoError};
use super::network::{self, NetworkError};
use super::traffic;
use crate::env::{Action, Env, EnvError, EpisodeOver, LaneShape, Layout, Scene, Step};
use crate::geometry::{Frame, Vec2};
use crate::observation::{Car, Grid, AHEAD, BEHIND, HALF_WIDTH};
use crate::outcome::Outcome;
use crate::params::{ParamsError, SimParams};
use crate::rng::Rng;
use crate::task::{Manoeuvre, SumoTask};
use crate::vehicle::{conflicts, CAR_LENGTH, EGO_LENGTH};
use std::ops::Sub;

/// The ego vehicle's id in SUMO.
const EGO: &str = "ego";

/// Why a SUMO intersection could not be set up or played.
#[derive(Debug, thiserror::Error)]
pub enum IntersectionError {
    #[error(transparent)]
    Sumo(#[from] SumoError),
    #[error(transparent)]
    Network(#[from] NetworkError),
    #[error(transparent)]
    Params(#[from] ParamsError),
}

impl From<IntersectionError> for EnvError {
    fn from(e: IntersectionError) -> EnvError {
        EnvError::new(e)
    }
}

impl From<SumoError> for EnvError {
    fn from(e: SumoError) -> EnvError {
        EnvError::new(e)
    }
}

/// One traffic stream: a lane of one direction, and its route geometry.
#[derive(Clone, Debug)]
struct Stream {
    route: &'static str,
    tail_route: &'static str,
    lane: u32,
    in_length: f64,
    via_length: f64,
    out_length: f64,
}

/// A SUMO intersection task.
pub struct Intersection {
    sumo: Sumo,
    task: SumoTask,
    params: SimParams,
    frame: Frame,
    layout: Layout,
    streams: Vec<Stream>,
    ego_route: &'static str,
    ego_depart_pos: f64,
    /// Ego odometer reading at which it has left the junction, m.
    junction_exit: f64,
    /// Ego odometer reading at which it is clear, m.
    clear_distance: f64,
    /// The ego's speed cap inside the junction (the turn's speed limit), m/s.
    junction_speed: f64,
    /// Radius of the vehicle query around the junction, m.
    range: f64,
    /// SUMO's clock when this environment took over the simulation, s.
    start_time: f64,
    /// Steps since then, across episodes (for SUMO's clock).
    total_steps: u64,
    // Episode state.
    rng: Rng,
    cars: Vec<(String, f64)>,
    next_car: u64,
    step: u32,
    sim_steps: u64,
    go_step: Option<u32>,
    ego_speed: f64,
    done: bool,
    crossed_in: Option<f64>,
    scene: Scene,
    obs: Grid,
}

fn v2((x, y): (f64, f64)) -> Vec2 {
    Vec2::new(x, y)
}

impl Intersection {
    /// Builds the task's network and starts SUMO on it.
    pub fn new(task: SumoTask, params: SimParams) -> Result<Intersection, IntersectionError> {
        params.validate()?;
        let lanes = params.lanes.unwrap_or(task.default_lanes());
        let net = network::build(&params, lanes)?;
        let args: Vec<String> = [
            "--net-file",
            &net.net_file.to_string_lossy(),
            "--route-files",
            &net.routes_file.to_string_lossy(),
            "--step-length",
            &params.step_length.to_string(),
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--duration-log.disable",
            "true",
            "--collision.check-junctions",
            "true",
            "--collision.action",
            "warn",
            "--collision.mingap-factor",
            "0",
            "--time-to-teleport",
            "-1",
            "--xml-validation",
            "never",
            "--seed",
            "0",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let mut sumo = Sumo::open(&args)?;

        let approach = "s_in_0";
        let approach_shape: Vec<Vec2> = sumo.lane_shape(approach)?.into_iter().map(v2).collect();
        let stop = *approach_shape.last().expect("lane shape");
        let before = approach_shape[approach_shape.len() - 2];
        let frame = Frame {
            origin: stop,
            heading_deg: stop.sub(before).angle_deg(),
        };
        let ego_depart_pos = sumo.lane_length(approach)? - 0.01;

        let (ego_route, exit_lane) = match task.manoeuvre() {
            Manoeuvre::Right => ("ego_right", "we_out_0".to_owned()),
            Manoeuvre::Left => ("ego_left", format!("ew_out_{}", lanes - 1)),
            Manoeuvre::Forward => ("ego_forward", "sn_out_0".to_owned()),
        };
        let via = sumo.via_lane(approach, &exit_lane)?;
        let via_length = sumo.lane_length(&via)?;
        let junction_speed = sumo.lane_max_speed(&via)?.min(params.ego_max_speed);
        let mut ego_path = vec![stop];
        ego_path.extend(sumo.lane_shape(&via)?.into_iter().map(v2));
        ego_path.extend(sumo.lane_shape(&exit_lane)?.into_iter().map(v2));
        let ego_path: Vec<Vec2> = ego_path.into_iter().map(|p| frame.to_local(p)).collect();

        let mut streams = Vec::new();
        let mut lane_shapes = Vec::new();
        for (dir, route, tail) in [("we", "we", "we_tail"), ("ew", "ew", "ew_tail")] {
            for i in 0..lanes {
                let (lin, lout) = (format!("{dir}_in_{i}"), format!("{dir}_out_{i}"));
                let lvia = sumo.via_lane(&lin, &lout)?;
                let mut shape: Vec<Vec2> = Vec::new();
                for l in [&lin, &lvia, &lout] {
                    shape.extend(
                        sumo.lane_shape(l)?
                            .into_iter()
                            .map(|p| frame.to_local(v2(p))),
                    );
                }
                streams.push(Stream {
                    route,
                    tail_route: tail,
                    lane: i,
                    in_length: sumo.lane_length(&lin)?,
                    via_length: sumo.lane_length(&lvia)?,
                    out_length: sumo.lane_length(&lout)?,
                });
                lane_shapes.push(LaneShape { id: lin, shape });
            }
        }
        let conflicts = conflicts(
            &ego_path,
            &lane_shapes,
            params.lane_width,
            params.ego_accel,
            junction_speed,
        );
        let junction = sumo
            .junction_shape("C")?
            .into_iter()
            .map(|p| frame.to_local(v2(p)))
            .collect();
        let range =
            (HALF_WIDTH.powi(2) + AHEAD.max(BEHIND).powi(2)).sqrt() + stop.norm() + CAR_LENGTH;
        let start_time = sumo.time()?;
        let layout = Layout {
            ego_path,
            lanes: lane_shapes,
            conflicts,
            lane_width: params.lane_width,
            junction,
        };
        Ok(Intersection {
            sumo,
            task,
            frame,
            layout,
            streams,
            ego_route,
            ego_depart_pos,
            junction_exit: via_length,
            clear_distance: via_length + EGO_LENGTH + params.clear_margin,
            junction_speed,
            range,
            start_time,
            total_steps: 0,
            rng: Rng::new(0),
            cars: Vec::new(),
            next_car: 0,
            step: 0,
            sim_steps: 0,
            go_step: None,
            ego_speed: 0.0,
            done: true,
            crossed_in: None,
            scene: Scene::default(),
            obs: Grid::from_cars(&[], 1.0),
            params,
        })
    }

    /// The task this environment plays.
    pub fn task(&self) -> SumoTask {
        self.task
    }

    /// The parameters in force.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// Radius of the vehicle subscription around the junction, m.
    pub fn range(&self) -> f64 {
        self.range
    }

    /// Puts a car at `pos` m along lane `index` of the eastbound (`we`) or
    /// westbound (`ew`) stream, driving at a constant `speed` that ignores
    /// other vehicles; it appears at the next step. For building exact
    /// scenes, e.g. in tests.
    pub fn place_car(
        &mut self,
        direction: &str,
        index: u32,
        pos: f64,
        speed: f64,
    ) -> Result<String, IntersectionError> {
        let route = if direction == "we" { "we" } else { "ew" };
        let id = format!("placed{}", self.next_car);
        self.next_car += 1;
        self.sumo.add_vehicle(
            &id,
            route,
            "car",
            index,
            &format!("{pos:.3}"),
            &format!("{speed:.3}"),
        )?;
        self.sumo.set_speed_mode(&id, 0)?;
        self.sumo.set_speed(&id, speed)?;
        self.cars.push((id.clone(), 1.0));
        Ok(id)
    }

    /// The ego's speed cap inside the junction, m/s.
    pub fn junction_speed(&self) -> f64 {
        self.junction_speed
    }

    /// The stop line in SUMO coordinates: the origin of the ego frame.
    pub fn frame(&self) -> Frame {
        self.frame
    }

    fn add_car(
        &mut self,
        route: &str,
        lane: u32,
        pos: &str,
        factor: f64,
    ) -> Result<(), IntersectionError> {
        let id = format!("t{}", self.next_car);
        self.next_car += 1;
        self.sumo
            .add_vehicle(&id, route, "car", lane, pos, "desired")?;
        self.sumo.set_speed_factor(&id, factor)?;
        self.cars.push((id, factor));
        Ok(())
    }

    /// The vehicles SUMO knows (in the network or waiting to enter).
    fn known_vehicles(&mut self) -> Result<std::collections::HashSet<String>, IntersectionError> {
        Ok(self.sumo.loaded_vehicle_ids()?.into_iter().collect())
    }

    /// One SUMO step with the traffic process: arrivals at every lane's
    /// start, and once a second the drivers' imperfection.
    fn advance(&mut self) -> Result<(), IntersectionError> {
        let p = self.params.arrival_per_step();
        for i in 0..self.streams.len() {
            if self.rng.bernoulli(p) {
                let factor = traffic::speed_factor(&mut self.rng, self.params.speed_dev);
                let (route, lane) = (self.streams[i].route, self.streams[i].lane);
                self.add_car(route, lane, "base", factor)?;
            }
        }
        let per_second = (1.0 / self.params.step_length).round().max(1.0) as u64;
        if self.params.sigma > 0.0 && self.sim_steps % per_second == 0 {
            // Every car draws its multiplier, also one that has just left
            // (the draws must not depend on SUMO's bookkeeping order); only
            // cars SUMO still knows get it, and the others are forgotten.
            let known = self.known_vehicles()?;
            let mut kept = Vec::with_capacity(self.cars.len());
            for (id, base) in std::mem::take(&mut self.cars) {
                let m = traffic::dawdle(&mut self.rng, self.params.sigma, self.params.speed_limit);
                if known.contains(id.as_str()) {
                    self.sumo.set_speed_factor(&id, base * m)?;
                    kept.push((id, base));
                }
            }
            self.cars = kept;
        }
        self.sumo.step()?;
        self.sim_steps += 1;
        self.total_steps += 1;
        Ok(())
    }

    /// Reads the traffic in range into the scene and the observation grid.
    fn observe(&mut self) -> Result<(), IntersectionError> {
        let dt = self.params.step_length;
        let now = self.start_time + self.total_steps as f64 * dt;
        let vehicles = self
            .sumo
            .vehicles_near("C", self.range, now - dt / 2.0, now + dt / 2.0)?;
        let cars: Vec<Car> = vehicles
            .into_iter()
            .filter(|v| v.id != EGO)
            .map(|v| {
                let dir = Vec2::from_angle_deg(v.angle_deg);
                let centre = Vec2::new(v.x, v.y).sub(dir.scale(CAR_LENGTH / 2.0));
                Car {
                    id: v.id,
                    pos: self.frame.to_local(centre),
                    speed: v.speed,
                    heading_deg: self.frame.to_local_angle(v.angle_deg),
                    size: None,
                }
            })
            .collect();
        self.obs = Grid::from_cars(&cars, self.params.speed_limit);
        self.scene = Scene {
            cars,
            step: self.step,
        };
        Ok(())
    }

    fn finish(&mut self, outcome: Outcome, reward: f64, steps: u32) -> Step {
        self.done = true;
        let terminal = self.params.terminal_reward(outcome);
        if outcome == Outcome::Success {
            let go = self.go_step.unwrap_or(self.step);
            self.crossed_in = Some((self.step - go) as f64 * self.params.step_length);
        }
        Step {
            obs: self.obs.clone(),
            reward: reward + terminal,
            steps,
            outcome: Some(outcome),
        }
    }

    fn drive(&mut self) -> Result<Step, IntersectionError> {
        self.go_step = Some(self.step);
        self.sumo.set_speed_mode(EGO, 0)?;
        let dt = self.params.step_length;
        let mut odometer = 0.0;
        let mut steps = 0;
        loop {
            if self.step >= self.params.max_steps {
                let r = steps as f64 * self.params.reward_step;
                return Ok(self.finish(Outcome::Timeout, r, steps));
            }
            let cap = if odometer < self.junction_exit {
                self.junction_speed
            } else {
                self.params.ego_max_speed
            };
            self.ego_speed = (self.ego_speed + self.params.ego_accel * dt).min(cap);
            self.sumo.set_speed(EGO, self.ego_speed)?;
            self.advance()?;
            self.step += 1;
            steps += 1;
            let r = steps as f64 * self.params.reward_step;
            if self.sumo.collided(EGO)? {
                self.observe()?;
                return Ok(self.finish(Outcome::Collision, r, steps));
            }
            odometer = self.sumo.distance(EGO)?;
            if odometer >= self.clear_distance {
                self.observe()?;
                return Ok(self.finish(Outcome::Success, r, steps));
            }
        }
    }
}

impl Env for Intersection {
    fn reset(&mut self, episode_seed: u64) -> Result<Grid, EnvError> {
        // Removes what is left of the previous episode (cars that have
        // driven off are gone already).
        let known = self.known_vehicles()?;
        for id in std::mem::take(&mut self.cars)
            .into_iter()
            .map(|(id, _)| id)
            .chain([EGO.to_owned()])
        {
            if known.contains(&id) {
                self.sumo.remove(&id)?;
            }
        }
        self.rng = Rng::new(episode_seed);
        self.step = 0;
        self.sim_steps = 0;
        self.go_step = None;
        self.ego_speed = 0.0;
        self.crossed_in = None;
        self.done = false;

        let p = &self.params;
        let (p_step, dt, v, dev, tau) = (
            p.arrival_per_step(),
            p.step_length,
            p.speed_limit,
            p.speed_dev,
            p.headway,
        );
        for s in self.streams.clone() {
            let route_length = s.in_length + s.via_length + s.out_length;
            for car in traffic::warm_layout(&mut self.rng, p_step, dt, v, dev, tau, route_length) {
                if car.pos <= s.in_length {
                    self.add_car(s.route, s.lane, &format!("{:.2}", car.pos), car.factor)?;
                } else if car.pos >= s.in_length + s.via_length + CAR_LENGTH {
                    let pos = car.pos - s.in_length - s.via_length;
                    self.add_car(s.tail_route, s.lane, &format!("{pos:.2}"), car.factor)?;
                }
            }
        }
        self.sumo.add_vehicle(
            EGO,
            self.ego_route,
            "ego",
            0,
            &format!("{:.2}", self.ego_depart_pos),
            "0",
        )?;
        self.sumo.set_speed_mode(EGO, 0)?;
        self.sumo.set_speed(EGO, 0.0)?;
        for _ in 0..self.params.warmup_steps.max(1) {
            self.advance()?;
        }
        self.observe()?;
        Ok(self.obs.clone())
    }

    fn step(&mut self, action: Action) -> Result<Step, EnvError> {
        if self.done {
            return Err(EnvError::from(EpisodeOver));
        }
        match action {
            Action::Go => Ok(self.drive()?),
            Action::Wait(k) => {
                let mut steps = 0;
                while steps < k && self.step < self.params.max_steps {
                    self.advance()?;
                    self.step += 1;
                    steps += 1;
                }
                let reward = steps as f64 * self.params.reward_step;
                if self.step >= self.params.max_steps {
                    self.observe()?;
                    return Ok(self.finish(Outcome::Timeout, reward, steps));
                }
                self.observe()?;
                Ok(Step {
                    obs: self.obs.clone(),
                    reward,
                    steps,
                    outcome: None,
                })
            }
        }
    }

    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn time_to_cross(&self) -> Option<f64> {
        self.crossed_in
    }
}
