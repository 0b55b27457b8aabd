//! The SUMO intersection tasks, on real SUMO through libsumo.
use xfer::rng::derive_seed;
use xfer::sim::observation::{cell_of, Grid};
use xfer::sim::policy::{Go, Ttc};
use xfer::sim::{geometry::Vec2, rollout, Action, Env, Intersection, Outcome, SimParams, SumoTask};

fn env(task: SumoTask, overrides: &[&str]) -> Intersection {
    let params = SimParams::default()
        .with_overrides(overrides.iter().copied())
        .unwrap();
    Intersection::new(task, params).unwrap()
}

/// A fixed sequence of decisions, with everything observable along the way.
fn trace(env: &mut Intersection, seed: u64) -> Vec<(Grid, f64, Option<Outcome>)> {
    let mut out = vec![(env.reset(seed).unwrap(), 0.0, None)];
    for action in [
        Action::Wait(2),
        Action::Wait(8),
        Action::Wait(1),
        Action::Wait(4),
        Action::Go,
    ] {
        let step = env.step(action).unwrap();
        let done = step.outcome.is_some();
        out.push((step.obs, step.reward, step.outcome));
        if done {
            break;
        }
    }
    out
}

#[test]
fn same_seed_gives_an_identical_episode_whatever_ran_before() {
    let mut e = env(SumoTask::Left2, &[]);
    let first = trace(&mut e, 42);
    let other = trace(&mut e, 7);
    let again = trace(&mut e, 42);
    assert_eq!(first, again);
    assert_ne!(
        first, other,
        "different seeds should give different traffic"
    );
    assert!(
        first[0].0.values.iter().any(|v| *v != 0.0),
        "warmed-up traffic is visible at the first decision"
    );
}

#[test]
fn go_on_an_empty_road_succeeds_on_every_task() {
    for task in SumoTask::ALL {
        let mut e = env(task, &["arrival_probability=0"]);
        let summary = rollout::run(&mut e, &mut Go, 3, 1).unwrap();
        assert_eq!(summary.successes, 3, "{task}: {summary:?}");
        let t = summary.mean_time_to_cross().unwrap();
        assert!(t > 1.0 && t < 10.0, "{task}: time to cross {t}");
    }
}

#[test]
fn blind_go_collides_often_and_ttc_beats_it_on_every_task() {
    for task in SumoTask::ALL {
        let mut e = env(task, &[]);
        let go = rollout::run(&mut e, &mut Go, 150, 3).unwrap();
        let ttc = rollout::run(
            &mut e,
            &mut Ttc {
                threshold: Ttc::DEFAULT_THRESHOLD,
            },
            150,
            3,
        )
        .unwrap();
        assert!(
            go.collision().estimate >= 0.15,
            "{task}: blind go collides only {:?}",
            go.collision()
        );
        assert!(
            ttc.successes > go.successes,
            "{task}: ttc {:?} vs go {:?}",
            ttc.success(),
            go.success()
        );
    }
}

#[test]
fn a_placed_car_lands_in_the_expected_cell_with_the_expected_values() {
    let mut e = env(
        SumoTask::Forward,
        &["arrival_probability=0", "warmup_steps=1"],
    );
    e.reset(derive_seed(0, 0)).unwrap();
    // Eastbound lane 0 starts at x = -road_length (SUMO coordinates) and its centre
    // line is at y = -1.6. A car placed with its front 50 m along, at
    // 10 m/s, is inserted at the end of the next step and has moved
    // 10 * 0.2 m one step later.
    let lane_pos = 50.0;
    e.place_car("we", 0, lane_pos, 10.0).unwrap();
    let step = e.step(Action::Wait(2)).unwrap();
    let front = Vec2::new(-e.params().road_length + lane_pos + 10.0 * 0.2, -1.6);
    let centre = front - Vec2::new(2.5, 0.0);
    let local = e.frame().to_local(centre);
    let car = &e.scene().cars[0];
    assert!(
        (car.pos.x - local.x).abs() < 0.05 && (car.pos.y - local.y).abs() < 0.05,
        "{:?} vs {local:?}",
        car.pos
    );
    let (row, col) = cell_of(local).unwrap();
    assert_eq!(step.obs.at(0, row, col), 1.0);
    assert!(
        (step.obs.at(1, row, col) - 0.5).abs() < 1e-4,
        "speed channel is 10/20"
    );
    assert!(
        (step.obs.at(2, row, col) - 0.5).abs() < 1e-4,
        "eastbound is +90 degrees, +0.5"
    );
    assert_eq!(
        step.obs.values.iter().filter(|v| **v != 0.0).count(),
        3,
        "exactly one cell is filled"
    );
    // The documented cell formula: 2 m rows from y = -4, 200/26 m columns from x = -100.
    assert_eq!(
        (row, col),
        (
            ((local.y + 4.0) / 2.0) as usize,
            ((local.x + 100.0) / (200.0 / 26.0)) as usize
        )
    );
}

#[test]
fn waiting_past_the_cap_times_out_with_step_penalties() {
    let mut e = env(SumoTask::Right, &["max_steps=10"]);
    e.reset(5).unwrap();
    let a = e.step(Action::Wait(8)).unwrap();
    assert_eq!((a.steps, a.outcome), (8, None));
    assert!((a.reward + 0.08).abs() < 1e-9);
    let b = e.step(Action::Wait(8)).unwrap();
    assert_eq!((b.steps, b.outcome), (2, Some(Outcome::Timeout)));
    assert!(
        e.step(Action::Go).is_err(),
        "a finished episode refuses further steps"
    );
}
