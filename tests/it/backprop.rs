//! The `rust` backend's gradient (`rl::backprop`) against libtorch's
//! autograd on the same weights and batches, drawn from the replay buffers
//! of real training runs on SUMO tasks and on a shipped recording; its
//! RMSProp (`rl::rmsprop`) against torch's `RMSprop`; the two backends
//! against each other; and the `tch` backend's step against the tensor
//! arithmetic it replaced. (The instruction-set variants: `tests/isa.rs`.)
use crate::common;
use xfer::rl::arch::{Own, Params, Tch, NAMES};
use xfer::rl::backprop::Backprop;
use xfer::rl::config::{Backend, DqnConfig};
use xfer::rl::dqn::Trainer;
use xfer::rl::layout;
use xfer::rl::network::QNetwork;
use xfer::rl::rmsprop::RmsProp;
use xfer::rl::tch_net::TchNet;
use xfer::rng::Rng;
use xfer::sim::{SimParams, SumoTask, Task};

/// A run of `iterations` on `task`, so that its replay holds real
/// observations and its weights have moved from their initial values.
fn trained(task: &Task, backend: Backend, iterations: u64) -> Trainer {
    let mut env = xfer::sim::open(task, SimParams::default()).unwrap();
    let mut t = Trainer::new(
        task.key(),
        SimParams::default(),
        DqnConfig {
            backend,
            ..DqnConfig::default()
        },
        3,
    );
    for _ in 0..iterations {
        t.iterate(env.as_mut()).unwrap();
    }
    t
}

/// Largest |a − b| per tensor relative to the largest |b| of that tensor.
fn relative_errors(a: &Params<Tch>, b: &Params<Tch>) -> Vec<(String, f32, f32)> {
    NAMES
        .iter()
        .zip(a.tensors().iter().zip(b.tensors()))
        .map(|(n, (x, y))| {
            let scale = y.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let worst = x
                .iter()
                .zip(y)
                .fold(0.0f32, |m, (p, q)| m.max((p - q).abs()));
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
        let (mut ours, mut tch32, mut exact) =
            (Params::<Own>::zeros(), Params::zeros(), Params::zeros());
        let loss = backprop.gradient(&mut t.net.inference(), &batch, &mut ours);
        let ours = layout::to_tch(&ours);
        let weights = t.net.tch_params();
        f32_ref.gradient(&weights, &TchNet::batch(&batch), &mut tch32);
        let exact_loss = f64_ref.gradient(&weights, &TchNet::batch(&batch), &mut exact);
        assert!(
            (loss - exact_loss).abs() <= 1e-5 * exact_loss.abs().max(1e-3),
            "{what}, batch {i}: loss {loss} vs {exact_loss}"
        );
        for ((name, err, scale), (_, tch_err, _)) in relative_errors(&ours, &exact)
            .into_iter()
            .zip(relative_errors(&tch32, &exact))
        {
            assert!(
                scale > 0.0,
                "{what}, batch {i}: the gradient of {name} is zero"
            );
            assert!(
                err <= 1e-4 && err <= (2.0 * tch_err).max(2e-5),
                "{what}, batch {i}: {name} is {err:e} (of its largest value {scale:e}) from f64; tch's f32 is {tch_err:e}"
            );
        }
    }
}

#[test]
fn the_gradient_equals_tch_autograd_on_real_batches() {
    common::one_torch_thread();
    for task in [SumoTask::Right, SumoTask::Challenge] {
        let t = trained(&Task::Sumo(task), Backend::Rust, 150);
        assert!(
            t.replay.len() >= 200,
            "{task}: only {} transitions",
            t.replay.len()
        );
        compare_on(&t, 20, &format!("{task} after 150 iterations"));
    }
    // A fresh network (all weights at their initial values) on a recording.
    let rec = Task::from_cli(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/recordings/synthetic-left/train.yaml"
    ))
    .unwrap();
    let mut t = trained(&rec, Backend::Rust, 100);
    compare_on(&t, 10, "recording after 100 iterations");
    t.net.import(&QNetwork::new(5).export()).unwrap();
    compare_on(&t, 10, "recording, fresh network");
}

/// A run of `iterations` on `task` with `backend`, and the replay index of
/// its first decision taken after a gradient step (with weights the backend
/// has changed).
fn trained_noting_the_first_step(
    task: &Task,
    backend: Backend,
    iterations: u64,
) -> (Trainer, usize) {
    let mut env = xfer::sim::open(task, SimParams::default()).unwrap();
    let mut t = Trainer::new(
        task.key(),
        SimParams::default(),
        DqnConfig {
            backend,
            ..DqnConfig::default()
        },
        3,
    );
    let mut first = None;
    for _ in 0..iterations {
        t.iterate(env.as_mut()).unwrap();
        if first.is_none() && t.replay.len() >= t.config.batch_size {
            first = Some(t.replay.len());
        }
    }
    (t, first.expect("no gradient step was taken"))
}

#[test]
fn both_backends_learn_and_differ_only_by_rounding_at_first() {
    common::one_torch_thread();
    let task = Task::Sumo(SumoTask::Right);
    let (rust, first) = trained_noting_the_first_step(&task, Backend::Rust, 100);
    let (tch, tch_first) = trained_noting_the_first_step(&task, Backend::Tch, 100);
    assert_eq!(first, tch_first);
    // Same seeds, same episodes while the weights are within rounding,
    // including the decisions taken after the backends' gradient steps.
    let (items, tch_items) = (&rust.replay.items, &tch.replay.items);
    let differ = items
        .iter()
        .zip(tch_items)
        .position(|(a, b)| a != b)
        .or((items.len() != tch_items.len()).then(|| items.len().min(tch_items.len())));
    assert_eq!(
        differ,
        None,
        "the backends' decisions differ from replay index {differ:?} on, of {} and {}; their gradient steps began at {first}",
        items.len(),
        tch_items.len()
    );
    eprintln!(
        "{} decisions alike, {} of them after the first gradient step",
        items.len(),
        items.len() - first
    );
    assert!(
        items.len() - first >= 100,
        "only {} decisions after the first gradient step",
        items.len() - first
    );
    let (a, b) = (rust.net.export(), tch.net.export());
    for ((name, _, x), (_, _, y)) in a.iter().zip(&b) {
        let worst = x
            .iter()
            .zip(y)
            .fold(0.0f32, |m, (p, q)| m.max((p - q).abs()));
        assert!(
            worst < 1e-3,
            "{name}: the two backends' weights drifted by {worst} in 100 iterations"
        );
    }
    assert_ne!(a, QNetwork::new(3).export(), "the weights did not move");
}

/// The `tch` backend's step (RMSProp into scratch tensors, the weights and
/// state copied out through the own layout's strides) gives the bits of the
/// plain out-of-place tensor arithmetic it replaced, so `backend: tch` runs
/// keep their results.
#[test]
fn the_tch_step_equals_out_of_place_tensor_arithmetic_to_the_bit() {
    common::one_torch_thread();
    use tch::{Device, Kind, Tensor};
    let mut t = trained(&Task::Sumo(SumoTask::Left2), Backend::Tch, 40);
    for _ in 0..3 {
        let reference = TchNet::with_params(&t.net.tch_params(), Device::Cpu);
        let mut square_avg: Vec<Tensor> = layout::to_tch(&t.opt.square_avg)
            .tensors()
            .iter()
            .map(|v| Tensor::from_slice(v))
            .collect();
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
        assert_eq!(
            t.net.tch_params().bits(),
            reference.params().bits(),
            "weights"
        );
        let mut want_sq = Params::<Tch>::zeros();
        for (sq, dst) in square_avg.iter().zip(want_sq.tensors_mut()) {
            let n = dst.len();
            sq.copy_data(dst, n);
        }
        assert_eq!(
            layout::to_tch(&t.opt.square_avg).bits(),
            want_sq.bits(),
            "RMSProp state"
        );
    }
}

/// torch's RMSprop (`torch.optim.RMSprop` in the project's Python
/// environment) and ours on the same weights and the same gradients.
/// Options, both sides: `lr`, `alpha` and `eps` of `DqnConfig::default()`
/// (5e-4, 0.95, 0.01), `centered=False`, `momentum=0`, `weight_decay=0`,
/// square averages starting at zero; torch's default (single-tensor) CPU
/// path and its foreach path, which give the same bits.
///
/// "To the bit" means f32 bit equality per element. It holds for the
/// squared-gradient averages after the first step (from zero state: both
/// round `(g·(1−α))·g` once). It does not hold beyond that, nor for the
/// weights, and cannot without changing every result xfer has computed:
/// torch fuses `sq·α + (g·(1−α))·g` into one multiply-add, updates
/// `p + (−lr·g) / avg` where ours is `p − g / avg · lr`, and its f32 square
/// root (ATen's vectorised one) is not the correctly rounded one ours is.
/// So, per element, the averages must agree within 2 ulp per step after the
/// first, and the weights within the rounding of the updates: one ulp of
/// the new weight and two of the update, summed over the steps. The test
/// prints how many elements differ at all.
#[test]
fn rmsprop_equals_torch_rmsprop_to_the_bit_where_defined_and_to_ulps_elsewhere() {
    common::one_torch_thread();
    const STEPS: usize = 5;
    let dir = tempfile::tempdir().unwrap();
    let t = trained(&Task::Sumo(SumoTask::Right), Backend::Rust, 100);
    let config = DqnConfig::default();
    // Real gradients, each at the trained weights, fed to both optimizers in turn.
    let mut rng = Rng::new(6);
    let mut backprop = Backprop::new();
    let grads: Vec<Params<Own>> = (0..STEPS)
        .map(|_| {
            let mut g = Params::zeros();
            backprop.gradient(
                &mut t.net.inference(),
                &t.replay.sample(&mut rng, 60),
                &mut g,
            );
            g
        })
        .collect();
    let write = |name: &str, p: &Params<Tch>| {
        std::fs::write(
            dir.path().join(name),
            p.values()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<u8>>(),
        )
        .unwrap()
    };
    write("weights.f32", &t.net.tch_params());
    for (k, g) in grads.iter().enumerate() {
        write(&format!("grad-{k}.f32"), &layout::to_tch(g));
    }
    let shapes: Vec<Vec<i64>> = t
        .net
        .tch_params()
        .named()
        .into_iter()
        .map(|(_, s, _)| s)
        .collect();
    let script = format!(
        r#"
import sys, numpy as np, torch
d, shapes, steps = sys.argv[1], {shapes:?}, {STEPS}
sizes = [int(np.prod(s)) for s in shapes]
def tensors(name):
    flat = np.fromfile(f"{{d}}/{{name}}", dtype="<f4")
    assert flat.size == sum(sizes), (name, flat.size)
    return [torch.from_numpy(x.copy()).reshape(s) for x, s in zip(np.split(flat, np.cumsum(sizes)[:-1]), shapes)]
for foreach in (False, True):
    params = [p.requires_grad_(True) for p in tensors("weights.f32")]
    opt = torch.optim.RMSprop(params, lr={lr:?}, alpha={alpha:?}, eps={eps:?}, centered=False, momentum=0, weight_decay=0, foreach=foreach)
    for k in range(steps):
        for p, g in zip(params, tensors(f"grad-{{k}}.f32")):
            p.grad = g
        opt.step()
        for what, ts in (("weights", params), ("square_avg", [opt.state[p]["square_avg"] for p in params])):
            np.concatenate([t.detach().numpy().ravel() for t in ts]).astype("<f4").tofile(f"{{d}}/torch-{{foreach}}-{{what}}-{{k}}.f32")
"#,
        lr = config.learning_rate,
        alpha = config.rms_alpha,
        eps = config.rms_eps,
    );
    let python = common::root().join(".venv/bin/python");
    let out = std::process::Command::new(&python)
        .args(["-c", &script])
        .arg(dir.path())
        .env("OMP_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}: {}",
        python.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let read = |name: String| -> Vec<f32> {
        std::fs::read(dir.path().join(name))
            .unwrap()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect()
    };
    // Distance in units in the last place (adjacent floats are 1 apart), and one ulp of |x|.
    let ordered = |x: f32| {
        if x.is_sign_negative() {
            -((x.to_bits() & 0x7fff_ffff) as i64)
        } else {
            x.to_bits() as i64
        }
    };
    let ulp = |x: f32| f32::from_bits(x.abs().to_bits() + 1) as f64 - x.abs() as f64;
    let mut weights = t.net.params().clone();
    let mut opt = RmsProp::new(config.learning_rate, config.rms_alpha, config.rms_eps);
    let mut before: Vec<f32> = t.net.tch_params().values().copied().collect();
    let mut tolerance = vec![0.0f64; before.len()];
    for (k, g) in grads.iter().enumerate() {
        let step = k + 1;
        opt.step(&mut weights, g);
        let ours_w: Vec<f32> = layout::to_tch(&weights).values().copied().collect();
        let ours_sq: Vec<f32> = layout::to_tch(&opt.square_avg).values().copied().collect();
        let (torch_w, torch_sq) = (
            read(format!("torch-False-weights-{k}.f32")),
            read(format!("torch-False-square_avg-{k}.f32")),
        );
        assert_eq!(
            read(format!("torch-True-weights-{k}.f32")),
            torch_w,
            "torch's foreach path, step {step}"
        );
        assert_eq!(
            read(format!("torch-True-square_avg-{k}.f32")),
            torch_sq,
            "torch's foreach path, step {step}"
        );
        // Averages: the same bits after the first step, then within 2 ulp more per step.
        let (mut sq_worst, mut sq_n) = (0, 0);
        for (i, (x, y)) in ours_sq.iter().zip(&torch_sq).enumerate() {
            let d = (ordered(*x) - ordered(*y)).unsigned_abs();
            assert!(
                d <= 2 * k as u64,
                "step {step}: square average {i} is {x:e}, torch's {y:e}: {d} ulp apart"
            );
            (sq_worst, sq_n) = (sq_worst.max(d), sq_n + (d != 0) as usize);
        }
        // Weights: within the rounding of each step's update, summed over the
        // steps: per step one ulp of the new weight and two of the update.
        let (mut w_worst, mut w_n) = (0.0f64, 0);
        for (i, ((&x, &y), &b)) in ours_w.iter().zip(&torch_w).zip(&before).enumerate() {
            tolerance[i] += ulp(x) + 2.0 * ulp(x - b);
            let d = (x as f64 - y as f64).abs();
            assert!(d <= tolerance[i], "step {step}: weight {i} is {x:e}, torch's {y:e} (it was {b:e}): {d:e} apart, more than {:e}", tolerance[i]);
            (w_worst, w_n) = (w_worst.max(d / tolerance[i]), w_n + (d != 0.0) as usize);
        }
        eprintln!(
            "step {step}: of {} values, {w_n} weights differ from torch's (at most {w_worst:.2} of the tolerance), {sq_n} square averages (at most {sq_worst} ulp)",
            ours_w.len()
        );
        before = ours_w;
    }
}
