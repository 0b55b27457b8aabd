//! Every compiled instruction-set variant of the Rust kernels (`rl::isa`)
//! gives the baseline's bits: the decision path (its constant fields and
//! Q-values), the `rust` backend's gradient, and RMSProp, on weights and
//! batches of a real training run on SUMO.
//!
//! A variant runs only where the CPU has its instruction set, so each
//! (kernel, variant) pair is a trial of its own, and one this CPU cannot run
//! is reported as ignored, with the reason, never as a pass (libtest-mimic:
//! `cargo test --test isa` lists them like any test). The line
//! `instruction-set variants on this CPU: …` says which ran.
use std::sync::OnceLock;

use libtest_mimic::{Arguments, Completion, Failed, Trial};
use xfer::rl::arch::{Own, Params};
use xfer::rl::backprop::Backprop;
use xfer::rl::config::DqnConfig;
use xfer::rl::dqn::Trainer;
use xfer::rl::inference::Inference;
use xfer::rl::isa::Variant;
use xfer::rl::replay::{fill, Transition};
use xfer::rl::rmsprop::RmsProp;
use xfer::rng::Rng;
use xfer::sim::observation::{CHANNELS, COLS, ROWS};
use xfer::sim::{SimParams, SumoTask, Task};

/// Weights and batches of a real run: 120 iterations of `left2`, seed 3.
struct Fixture {
    weights: Params<Own>,
    batches: Vec<Vec<Transition>>,
}

/// Made once, by the first trial that needs it (libsumo runs one
/// simulation per process, so never by two threads at once).
fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let task = Task::Sumo(SumoTask::Left2);
        let mut env = xfer::sim::open(&task, SimParams::default()).unwrap();
        let mut t = Trainer::new(task.key(), SimParams::default(), DqnConfig::default(), 3);
        for _ in 0..120 {
            t.iterate(env.as_mut()).unwrap();
        }
        let mut rng = Rng::new(2);
        let batches = (0..5)
            .map(|_| t.replay.sample(&mut rng, 60).into_iter().cloned().collect())
            .collect();
        let weights = t.net.params().clone();
        Fixture { weights, batches }
    })
}

/// Runs `kernel` on `variant` and on the baseline and compares the bits it
/// returns; ignored where the CPU lacks the variant's instruction set.
fn trial(name: &'static str, variant: Variant, kernel: fn(Variant) -> Vec<u32>) -> Trial {
    Trial::ignorable_test(format!("{name}::{}", variant.name()), move || {
        if !variant.available() {
            return Ok(Completion::ignored_with(format!(
                "this CPU lacks {}",
                variant.feature().unwrap_or("?")
            )));
        }
        if variant.isa().variant() != variant {
            return Err(Failed::from(format!(
                "asking for {variant:?} runs {:?}",
                variant.isa().variant()
            )));
        }
        let (got, want) = (kernel(variant), kernel(Variant::Baseline));
        if got.is_empty() || got.len() != want.len() {
            return Err(Failed::from(format!(
                "{} values against the baseline's {}",
                got.len(),
                want.len()
            )));
        }
        match got.iter().zip(&want).position(|(a, b)| a != b) {
            None => Ok(Completion::Completed),
            Some(i) => Err(Failed::from(format!(
                "value {i} of {}: {:#010x}, the baseline's {:#010x}",
                got.len(),
                got[i],
                want[i]
            ))),
        }
    })
    // Ignored in the listing too, so that a runner that lists first
    // (cargo-nextest) shows it as skipped rather than running it as a pass.
    .with_ignored_flag(!variant.available())
}

/// The decision path's constant fields and Q-values on the fixture's
/// observations and on random grids with up to 12 cars.
fn decision_path(variant: Variant) -> Vec<u32> {
    let f = fixture();
    let n = CHANNELS * ROWS * COLS;
    let mut grids: Vec<Vec<f32>> = f
        .batches
        .iter()
        .flatten()
        .map(|t| {
            let mut g = vec![0.0; n];
            fill(&t.cells, &mut g);
            g
        })
        .collect();
    let mut rng = Rng::new(9);
    for k in 0..20 {
        let mut g = vec![0.0f32; n];
        for _ in 0..(1 + k % 12) {
            let i = rng.below((ROWS * COLS) as u64) as usize;
            g[i] = 1.0;
            g[ROWS * COLS + i] = rng.below(100) as f32 / 100.0;
            g[2 * ROWS * COLS + i] = rng.below(3) as f32 * 0.5 - 0.5;
        }
        grids.push(g);
    }
    let mut net = Inference::with_weights(f.weights.clone());
    net.refresh_on_isa(variant.isa());
    let mut bits: Vec<u32> = net
        .constant_fields()
        .iter()
        .flat_map(|v| v.iter().map(|x| x.to_bits()))
        .collect();
    bits.extend(
        grids
            .iter()
            .flat_map(|g| net.q_values_on_isa(g, variant.isa()).map(f32::to_bits)),
    );
    bits
}

/// The loss and gradient of each of the fixture's batches.
fn gradient(variant: Variant) -> Vec<u32> {
    let f = fixture();
    let mut inf = Inference::with_weights(f.weights.clone());
    let mut b = Backprop::new();
    let mut bits = Vec::new();
    for batch in &f.batches {
        let batch: Vec<&Transition> = batch.iter().collect();
        let mut g = Params::zeros();
        let loss = b.gradient_on_isa(&mut inf, &batch, &mut g, variant.isa());
        bits.extend([(loss.to_bits() >> 32) as u32, loss.to_bits() as u32]);
        bits.extend(g.bits());
    }
    bits
}

/// Weights and RMSProp state after three steps on random gradients.
fn rmsprop(variant: Variant) -> Vec<u32> {
    let mut rng = Rng::new(4);
    let mut fill = |scale: f64| {
        let mut p = Params::<Own>::zeros();
        for v in p.values_mut() {
            *v = (rng.normal() * scale) as f32;
        }
        p
    };
    let (mut params, grads) = (fill(0.1), fill(0.01));
    let before = params.clone();
    let mut opt = RmsProp::new(5e-4, 0.95, 0.01);
    for _ in 0..3 {
        opt.step_on_isa(&mut params, &grads, variant.isa());
    }
    assert_ne!(params, before, "the update moved nothing");
    [params.bits(), opt.square_avg.bits()].concat()
}

fn main() {
    let args = Arguments::from_args();
    let ran: Vec<String> = Variant::ALL
        .iter()
        .map(|v| {
            format!(
                "{} {}",
                v.name(),
                if v.available() {
                    "runs"
                } else {
                    "cannot run (ignored)"
                }
            )
        })
        .collect();
    eprintln!("instruction-set variants on this CPU: {}", ran.join(", "));
    let mut trials = Vec::new();
    for variant in [Variant::Avx512, Variant::Avx2] {
        trials.push(trial("decision_path", variant, decision_path));
        trials.push(trial("gradient", variant, gradient));
        trials.push(trial("rmsprop", variant, rmsprop));
    }
    libtest_mimic::run(&args, trials).exit();
}
