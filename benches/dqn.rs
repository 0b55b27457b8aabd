//! DQN costs: a gradient step on each backend (`rust`, `tch`) against a bare
//! tch loop on the same network and batch and against PyTorch eager from
//! Python, one greedy decision
//! (the batch-1 path, the old tch path and PyTorch eager), the cost of
//! refreshing the batch-1 path's constant fields after a step, training iterations per second,
//! peak RSS of a training process, and two training processes side by side.
//!
//! `./scripts/bench.sh --bench dqn`; `XFER_BENCH_QUICK=1` stops after the
//! per-step figures. Every figure is a median of repeated measurements taken
//! in this one run; PyTorch eager (the project's Python environment, one
//! thread) is measured before and after xfer's figures and the mean of the
//! two is used. Compare ratios, not absolute times, on a noisy machine.
use std::process::Command;
use std::time::Instant;

use tch::nn::OptimizerConfig;
use tch::{nn, Kind};
use xfer::rl::config::{Backend, DqnConfig};
use xfer::rl::dqn::Trainer;
use xfer::rl::isa::Isa;
use xfer::rl::tch_net::TchNet;
use xfer::sim::{Env, Intersection, SimParams, SumoTask};

/// PyTorch eager from Python on the same network: prints the median µs of a
/// greedy decision (batch-1 forward under `no_grad`, argmax read back) and
/// of a gradient step (batch 60: forward, gather, MSE, backward, RMSprop).
const EAGER: &str = r#"
import time, torch, torch.nn as nn, torch.nn.functional as F
torch.set_num_threads(1)
torch.manual_seed(0)
class Q(nn.Module):
    def __init__(s):
        super().__init__()
        s.conv1 = nn.Conv2d(3, 32, 6, 2); s.conv2 = nn.Conv2d(32, 64, 3, 2)
        s.fc = nn.Linear(960, 100); s.out = nn.Linear(100, 5)
    def forward(s, x):
        x = F.leaky_relu(s.conv1(x)); x = F.leaky_relu(s.conv2(x))
        return s.out(F.leaky_relu(s.fc(x.flatten(1))))
net = Q()
def grid():
    g = torch.zeros(3, 18, 26)
    for _ in range(4):
        r, c = torch.randint(18, ()), torch.randint(26, ())
        g[0, r, c] = 1.0; g[1, r, c] = torch.rand(()); g[2, r, c] = 0.5
    return g
def median(f, n):
    ts = []
    for _ in range(n):
        s = time.perf_counter(); f(); ts.append((time.perf_counter() - s) * 1e6)
    return sorted(ts)[len(ts) // 2]
x1 = grid().unsqueeze(0)
def decide():
    with torch.no_grad():
        return int(net(x1).argmax())
xb = torch.stack([grid() for _ in range(60)])
a = torch.randint(5, (60, 1)); t = torch.rand(60, 1)
opt = torch.optim.RMSprop(net.parameters(), lr=5e-4, alpha=0.95, eps=0.01)
def step():
    q = net(xb).gather(1, a); loss = ((q - t) ** 2).mean()
    opt.zero_grad(); loss.backward(); opt.step()
median(decide, 500); median(step, 50)
print(median(decide, 5000), median(step, 600))
"#;

/// Runs `EAGER` in the project's Python environment: (decision µs, step µs).
fn pytorch_eager() -> (f64, f64) {
    let python = std::env::var("VIRTUAL_ENV")
        .map(|v| format!("{v}/bin/python"))
        .unwrap_or_else(|_| format!("{}/.venv/bin/python", env!("CARGO_MANIFEST_DIR")));
    let out = Command::new(&python)
        .args(["-c", EAGER])
        .env("OMP_NUM_THREADS", "1")
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "PyTorch eager: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut it = text.split_whitespace().map(|x| x.parse::<f64>().unwrap());
    (it.next().unwrap(), it.next().unwrap())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

fn config(backend: Backend) -> DqnConfig {
    DqnConfig {
        backend,
        ..DqnConfig::default()
    }
}

/// Child mode: train `iterations` on right and print "it/s rss_mb".
fn child(iterations: u64) {
    let mut env = Intersection::new(SumoTask::Right, SimParams::default()).unwrap();
    let mut t = Trainer::new(
        xfer::sim::Task::Sumo(SumoTask::Right).key(),
        SimParams::default(),
        DqnConfig::default(),
        1,
    );
    for _ in 0..200 {
        t.iterate(&mut env).unwrap();
    }
    let start = Instant::now();
    for _ in 0..iterations {
        t.iterate(&mut env).unwrap();
    }
    println!(
        "{} {}",
        iterations as f64 / start.elapsed().as_secs_f64(),
        peak_rss_mb()
    );
}

fn spawn_children(n: usize, iterations: u64) -> Vec<(f64, f64)> {
    let me = std::env::current_exe().unwrap();
    let kids: Vec<_> = (0..n)
        .map(|_| {
            Command::new(&me)
                .env("XFER_BENCH_CHILD", iterations.to_string())
                .stdout(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    kids.into_iter()
        .map(|k| {
            let out = String::from_utf8(k.wait_with_output().unwrap().stdout).unwrap();
            let mut it = out.split_whitespace().map(|x| x.parse::<f64>().unwrap());
            (it.next().unwrap(), it.next().unwrap())
        })
        .collect()
}

fn main() {
    if let Ok(n) = std::env::var("XFER_BENCH_CHILD") {
        return child(n.parse().unwrap());
    }
    tch::set_num_threads(1);
    let eager_before = pytorch_eager();
    let mut env = Intersection::new(SumoTask::Right, SimParams::default()).unwrap();
    let mut t = Trainer::new(
        xfer::sim::Task::Sumo(SumoTask::Right).key(),
        SimParams::default(),
        DqnConfig::default(),
        1,
    );
    while t.replay.len() < 5000 {
        t.iterate(&mut env).unwrap();
    }

    // Gradient step: xfer's on each backend (sampling + forward + backward
    // + RMSProp, from the same replay and weights) and a bare tch loop
    // (fixed batch, tch's RMSprop) on the same network shape.
    let mut tt = Trainer::new(
        t.task.clone(),
        SimParams::default(),
        config(Backend::Tch),
        1,
    );
    tt.replay = t.replay.clone();
    tt.net.import(&t.net.export()).unwrap();
    let bare_net = TchNet::new(2, tch::Device::Cpu);
    let mut opt = nn::RmsProp {
        alpha: 0.95,
        eps: 0.01,
        ..Default::default()
    }
    .build(bare_net.var_store(), 5e-4)
    .unwrap();
    let mut sampler = xfer::rng::Rng::new(3);
    let (obs, actions, targets) = TchNet::batch(&t.replay.sample(&mut sampler, 60));
    let (mut rust_us, mut tch_us, mut bare_us, mut sample_us, mut refresh_us) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..600 {
        let s = Instant::now();
        t.gradient_step();
        rust_us.push(s.elapsed().as_secs_f64() * 1e6);
        let s = Instant::now();
        t.net.refresh_decision_path();
        refresh_us.push(s.elapsed().as_secs_f64() * 1e6);
        let s = Instant::now();
        tt.gradient_step();
        tch_us.push(s.elapsed().as_secs_f64() * 1e6);
        let s = Instant::now();
        let q = bare_net.forward(&obs).gather(1, &actions, false);
        let loss = (q - &targets).square().mean(Kind::Float);
        opt.backward_step(&loss);
        bare_us.push(s.elapsed().as_secs_f64() * 1e6);
        let s = Instant::now();
        std::hint::black_box(t.replay.sample(&mut sampler, 60));
        sample_us.push(s.elapsed().as_secs_f64() * 1e6);
    }
    let (x, xt, b, smp, refresh) = (
        median(rust_us),
        median(tch_us),
        median(bare_us),
        median(sample_us),
        median(refresh_us),
    );

    // The rust backend's gradient alone, per compiled variant (same bits).
    let batch = t.replay.sample(&mut sampler, 60);
    let mut backprop = xfer::rl::backprop::Backprop::new();
    let mut grads = xfer::rl::arch::Params::zeros();
    let isa_us: Vec<(&str, f64)> = [
        ("widest the CPU has", Isa::Best),
        ("AVX2", Isa::Avx2),
        ("baseline x86-64", Isa::Baseline),
    ]
    .into_iter()
    .map(|(name, isa)| {
        let mut v = Vec::new();
        for _ in 0..300 {
            let s = Instant::now();
            backprop.gradient_on_isa(&mut t.net.inference(), &batch, &mut grads, isa);
            v.push(s.elapsed().as_secs_f64() * 1e6);
        }
        (name, median(v))
    })
    .collect();

    // One greedy decision on each of the observations of 300 random
    // episodes on right (3–4 cars in range), by the batch-1 path and by tch.
    let mut rng = xfer::rng::Rng::new(5);
    let mut grids = Vec::new();
    for e in 0..300 {
        grids.push(env.reset(1000 + e).unwrap());
        loop {
            let s = env
                .step(xfer::sim::Action::ALL[rng.below(5) as usize])
                .unwrap();
            if s.outcome.is_some() {
                break;
            }
            grids.push(s.obs);
        }
    }
    let reference = TchNet::with_params(&t.net.tch_params(), tch::Device::Cpu);
    let (mut fast_us, mut tch_us) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        for g in &grids {
            let s = Instant::now();
            std::hint::black_box(t.net.greedy(g));
            fast_us.push(s.elapsed().as_secs_f64() * 1e6);
            let s = Instant::now();
            std::hint::black_box(xfer::rl::inference::argmax(&reference.q_values(g)));
            tch_us.push(s.elapsed().as_secs_f64() * 1e6);
        }
    }
    let (fast, tch_fwd) = (median(fast_us), median(tch_us));
    let eager_after = pytorch_eager();
    let eager_fwd = (eager_before.0 + eager_after.0) / 2.0;
    let eager_step = (eager_before.1 + eager_after.1) / 2.0;

    println!("| measure | value |");
    println!("|---|---|");
    println!("| gradient step, xfer `backend: rust` (sample batch of 60 + forward + backward + RMSProp) | {x:.0} µs |");
    println!("| gradient step, xfer `backend: tch`, 1 thread | {xt:.0} µs |");
    println!("| gradient step, bare tch loop (fixed batch, tch RMSprop), 1 thread | {b:.0} µs |");
    println!(
        "| gradient step, PyTorch eager from Python (fixed batch, torch.optim.RMSprop), 1 thread | {eager_step:.0} µs (before {:.0}, after {:.0}) |",
        eager_before.1, eager_after.1
    );
    println!("| of which batch sampling in xfer's step | {smp:.1} µs |");
    for (name, us) in &isa_us {
        println!("| rust backend's gradient alone (no RMSProp), {name} variant | {us:.0} µs |");
    }
    println!("| xfer tch / bare | {:.3} |", xt / b);
    println!("| xfer rust / PyTorch eager | {:.3} |", x / eager_step);
    println!("| xfer tch / PyTorch eager | {:.3} |", xt / eager_step);
    println!(
        "| greedy decision, batch-1 path ({} grids of right) | {fast:.1} µs |",
        grids.len()
    );
    println!("| greedy decision, tch (same grids) | {tch_fwd:.1} µs |");
    println!("| greedy decision, PyTorch eager from Python | {eager_fwd:.1} µs (before {:.1}, after {:.1}) |", eager_before.0, eager_after.0);
    println!("| batch-1 path / PyTorch eager | {:.3} |", fast / eager_fwd);
    println!("| tch / PyTorch eager | {:.3} |", tch_fwd / eager_fwd);
    println!("| refreshing the batch-1 path's constant fields (once per gradient step) | {refresh:.1} µs ({:.1}% of xfer's step) |", 100.0 * refresh / x);
    if std::env::var_os("XFER_BENCH_QUICK").is_some() {
        return;
    }

    for task in SumoTask::ALL {
        drop(env);
        env = Intersection::new(task, SimParams::default()).unwrap();
        let mut rates = Vec::new();
        for backend in [Backend::Rust, Backend::Tch] {
            let mut tt = Trainer::new(
                xfer::sim::Task::Sumo(task).key(),
                SimParams::default(),
                config(backend),
                1,
            );
            for _ in 0..300 {
                tt.iterate(&mut env).unwrap();
            }
            let s = Instant::now();
            for _ in 0..700 {
                tt.iterate(&mut env).unwrap();
            }
            rates.push(700.0 / s.elapsed().as_secs_f64());
        }
        println!("| training iterations/s on {task} (iterations 300–1000), rust / tch | {:.0} / {:.0} ({:.2}×) |", rates[0], rates[1], rates[0] / rates[1]);
    }
    drop(env);

    let one = spawn_children(1, 3000);
    let two = spawn_children(2, 3000);
    let single = one[0].0;
    let pair: f64 = two.iter().map(|r| r.0).sum();
    let rss = one.iter().chain(&two).map(|r| r.1).fold(0.0, f64::max);
    println!("| one training process on right, iterations/s | {single:.0} |");
    println!(
        "| two side by side, iterations/s together | {pair:.0} ({:.2}×) |",
        pair / single
    );
    println!(
        "| peak RSS of a training process (3200 iterations, replay up to 100k) | {rss:.0} MB |"
    );
}
