//! The `rust` backend's gradient (`rl::backprop`) against libtorch's
//! autograd on the same weights and batches, drawn from the replay buffers
//! of real training runs on SUMO tasks and on a shipped recording; its
//! instruction-set variants against each other (the same bits); and the
//! `tch` backend resuming exactly like the default one.
use xfer::rl::backprop::Backprop;
use xfer::rl::config::{Backend, DqnConfig};
use xfer::rl::dqn::Trainer;
use xfer::rl::isa::Isa;
use xfer::rl::layout;
use xfer::rl::network::{Params, QNetwork, NAMES};
use xfer::rl::tch_net::TchNet;
use xfer::rng::Rng;
use xfer::sim::{SimParams, SumoTask, Task};

/// A run of `iterations` on `task`, so that its replay holds real
/// observations and its weights have moved from their initial values.
fn trained(task: &Task, backend: Backend, iterations: u64) -> Trainer {
    let mut env = xfer::sim::open(task, SimParams::default()).unwrap();
    let mut t = Trainer::new(task.key(), SimParams::default(), DqnConfig { backend, ..DqnConfig::default() }, 3);
    for _ in 0..iterations {
        t.iterate(env.as_mut()).unwrap();
    }
    t
}

/// Largest |a − b| per tensor relative to the largest |b| of that tensor.
fn relative_errors(a: &Params, b: &Params) -> Vec<(String, f32, f32)> {
    NAMES
        .iter()
        .zip(a.0.iter().zip(&b.0))
        .map(|(n, (x, y))| {
            let scale = y.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let worst = x.iter().zip(y).fold(0.0f32, |m, (p, q)| m.max((p - q).abs()));
            (n.to_string(), worst / scale.max(1e-12), scale)
        })
        .collect()
}

/// Our gradient and tch's (f32) against tch's in f64, batch by batch: ours
/// within 1e-4 of the largest value of each tensor, and never more than
/// twice as far from f64 as tch's f32 is (or 2e-5).
fn compare_on(t: &Trainer, batches: usize, what: &str) {
    let mut rng = Rng::new(11);
    let mut backprop = Backprop::new();
    let mut f32_ref = TchNet::with_params(&t.net.tch_params(), tch::Device::Cpu);
    let mut f64_ref = TchNet::with_params(&t.net.tch_params(), tch::Device::Cpu);
    f64_ref.double();
    for i in 0..batches {
        let batch = t.replay.sample(&mut rng, 60);
        let (mut ours, mut tch32, mut exact) = (Params::zeros(), Params::zeros(), Params::zeros());
        let loss = backprop.gradient(&t.net, &batch, &mut ours);
        let ours = layout::to_tch(&ours);
        let weights = t.net.tch_params();
        f32_ref.gradient(&weights, &TchNet::batch(&batch), &mut tch32);
        let exact_loss = f64_ref.gradient(&weights, &TchNet::batch(&batch), &mut exact);
        assert!((loss - exact_loss).abs() <= 1e-5 * exact_loss.abs().max(1e-3), "{what}, batch {i}: loss {loss} vs {exact_loss}");
        for ((name, err, scale), (_, tch_err, _)) in relative_errors(&ours, &exact).into_iter().zip(relative_errors(&tch32, &exact)) {
            assert!(scale > 0.0, "{what}, batch {i}: the gradient of {name} is zero");
            assert!(
                err <= 1e-4 && err <= (2.0 * tch_err).max(2e-5),
                "{what}, batch {i}: {name} is {err:e} (of its largest value {scale:e}) from f64; tch's f32 is {tch_err:e}"
            );
        }
    }
}

#[test]
fn the_gradient_equals_tch_autograd_on_real_batches() {
    for task in [SumoTask::Right, SumoTask::Challenge] {
        let t = trained(&Task::Sumo(task), Backend::Rust, 150);
        assert!(t.replay.len() >= 200, "{task}: only {} transitions", t.replay.len());
        compare_on(&t, 20, &format!("{task} after 150 iterations"));
    }
    // A fresh network (all weights at their initial values) on a recording.
    let rec = Task::from_cli(concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/synthetic-left/train.yaml")).unwrap();
    let mut t = trained(&rec, Backend::Rust, 100);
    compare_on(&t, 10, "recording after 100 iterations");
    t.net.import(&QNetwork::new(5).export()).unwrap();
    compare_on(&t, 10, "recording, fresh network");
}

#[test]
fn every_instruction_set_variant_gives_the_same_bits() {
    let t = trained(&Task::Sumo(SumoTask::Left2), Backend::Rust, 120);
    let mut rng = Rng::new(2);
    let mut b = Backprop::new();
    for _ in 0..5 {
        let batch = t.replay.sample(&mut rng, 60);
        let runs: Vec<(f64, Params)> = [Isa::Best, Isa::Avx2, Isa::Baseline]
            .into_iter()
            .map(|isa| {
                let mut g = Params::zeros();
                (b.gradient_on_isa(&t.net, &batch, &mut g, isa), g)
            })
            .collect();
        for r in &runs[1..] {
            assert_eq!(r.0.to_bits(), runs[0].0.to_bits());
            assert!(r.1 .0.iter().flatten().zip(runs[0].1 .0.iter().flatten()).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }
}

#[test]
fn both_backends_learn_and_differ_only_by_rounding_at_first() {
    let task = Task::Sumo(SumoTask::Right);
    let rust = trained(&task, Backend::Rust, 60);
    let tch = trained(&task, Backend::Tch, 60);
    // Same seeds, same episodes while the weights are within rounding.
    assert_eq!(rust.replay.items[..20], tch.replay.items[..20]);
    let (a, b) = (rust.net.export(), tch.net.export());
    for ((name, _, x), (_, _, y)) in a.iter().zip(&b) {
        let worst = x.iter().zip(y).fold(0.0f32, |m, (p, q)| m.max((p - q).abs()));
        assert!(worst < 1e-3, "{name}: the two backends' weights drifted by {worst} in 60 iterations");
    }
    assert_ne!(a, QNetwork::new(3).export(), "the weights did not move");
}

/// The `tch` backend's step (RMSProp into scratch tensors, the weights and
/// state copied out through the own layout's strides) gives the bits of the
/// plain out-of-place tensor arithmetic it replaced, so `backend: tch` runs
/// keep their results.
#[test]
fn the_tch_step_equals_out_of_place_tensor_arithmetic_to_the_bit() {
    use tch::{Device, Kind, Tensor};
    let mut t = trained(&Task::Sumo(SumoTask::Left2), Backend::Tch, 40);
    for _ in 0..3 {
        let reference = TchNet::with_params(&t.net.tch_params(), Device::Cpu);
        let mut square_avg: Vec<Tensor> = layout::to_tch(&t.opt.square_avg).0.iter().map(|v| Tensor::from_slice(v)).collect();
        let batch = t.replay.sample(&mut t.sampler.clone(), t.config.batch_size);
        let (obs, actions, targets) = TchNet::batch(&batch);
        let q = reference.forward(&obs).gather(1, &actions, false);
        let loss = (q - targets).square().mean(Kind::Float);
        loss.backward();
        let (lr, alpha, eps) = (t.opt.lr, t.opt.alpha, t.opt.eps);
        tch::no_grad(|| {
            for (mut p, sq) in reference.variables().into_iter().zip(square_avg.iter_mut()) {
                let g = p.grad().reshape([-1]);
                let _ = sq.g_mul_scalar_(alpha);
                let _ = sq.addcmul_(&(&g * (1.0 - alpha)), &g);
                let denom = sq.sqrt() + eps;
                let _ = p.g_sub_(&(&g / denom * lr).reshape(p.size()));
            }
        });
        let want_loss = loss.double_value(&[]);
        let got_loss = t.gradient_step();
        assert_eq!(got_loss.to_bits(), want_loss.to_bits());
        let bits = |p: &Params| p.0.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&t.net.tch_params()), bits(&reference.params()), "weights");
        let mut want_sq = Params::zeros();
        for (sq, dst) in square_avg.iter().zip(want_sq.0.iter_mut()) {
            let n = dst.len();
            sq.copy_data(dst, n);
        }
        assert_eq!(bits(&layout::to_tch(&t.opt.square_avg)), bits(&want_sq), "RMSProp state");
    }
}
