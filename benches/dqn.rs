//! DQN costs: a gradient step against a bare tch loop on the same network
//! and batch, one greedy decision, training iterations per second, peak RSS
//! of a training process, and two training processes side by side.
//!
//! `./scripts/bench.sh --bench dqn`. Every figure is a median of repeated
//! measurements taken in this one run; compare ratios, not absolute times,
//! on a noisy machine.
use std::process::Command;
use std::time::Instant;

use tch::nn::OptimizerConfig;
use tch::{nn, Kind};
use xfer::rl::dqn::{DqnConfig, Trainer};
use xfer::rl::network::QNetwork;
use xfer::sim::{Env, Intersection, SimParams, SumoTask};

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

/// Child mode: train `iterations` on right and print "it/s rss_mb".
fn child(iterations: u64) {
    let mut env = Intersection::new(SumoTask::Right, SimParams::default()).unwrap();
    let mut t = Trainer::new(xfer::sim::Task::Sumo(SumoTask::Right).key(), SimParams::default(), DqnConfig::default(), 1);
    for _ in 0..200 {
        t.iterate(&mut env).unwrap();
    }
    let start = Instant::now();
    for _ in 0..iterations {
        t.iterate(&mut env).unwrap();
    }
    println!("{} {}", iterations as f64 / start.elapsed().as_secs_f64(), peak_rss_mb());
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
    let mut env = Intersection::new(SumoTask::Right, SimParams::default()).unwrap();
    let mut t = Trainer::new(xfer::sim::Task::Sumo(SumoTask::Right).key(), SimParams::default(), DqnConfig::default(), 1);
    while t.replay.len() < 5000 {
        t.iterate(&mut env).unwrap();
    }

    // Gradient step: xfer's (sampling + forward + backward + RMSProp) and a
    // bare tch loop (fixed batch, tch's RMSprop) on the same network shape.
    let bare_net = QNetwork::new(2);
    let mut opt = nn::RmsProp { alpha: 0.95, eps: 0.01, ..Default::default() }.build(&bare_net.vs, 5e-4).unwrap();
    let mut sampler = xfer::rng::Rng::new(3);
    let (obs, actions, targets) = t.replay.sample(&mut sampler, 60);
    let (mut xfer_us, mut bare_us, mut sample_us) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..600 {
        let s = Instant::now();
        t.gradient_step();
        xfer_us.push(s.elapsed().as_secs_f64() * 1e6);
        let s = Instant::now();
        let q = bare_net.forward(&obs).gather(1, &actions, false);
        let loss = (q - &targets).square().mean(Kind::Float);
        opt.backward_step(&loss);
        bare_us.push(s.elapsed().as_secs_f64() * 1e6);
        let s = Instant::now();
        let _ = t.replay.sample(&mut sampler, 60);
        sample_us.push(s.elapsed().as_secs_f64() * 1e6);
    }
    let (x, b, smp) = (median(xfer_us), median(bare_us), median(sample_us));

    // One greedy decision on a real observation.
    let grid = env.reset(77).unwrap();
    let mut greedy_us = Vec::new();
    for _ in 0..5000 {
        let s = Instant::now();
        std::hint::black_box(t.net.greedy(&grid));
        greedy_us.push(s.elapsed().as_secs_f64() * 1e6);
    }

    println!("| measure | value |");
    println!("|---|---|");
    println!("| gradient step, xfer (sample batch of 60 + forward + backward + RMSProp), 1 thread | {x:.0} µs |");
    println!("| gradient step, bare tch loop (fixed batch, tch RMSprop), 1 thread | {b:.0} µs |");
    println!("| of which batch sampling in xfer's step | {smp:.0} µs |");
    println!("| xfer / bare | {:.3} |", x / b);
    println!("| greedy decision (forward pass on one grid) | {:.1} µs |", median(greedy_us));

    for task in SumoTask::ALL {
        drop(env);
        env = Intersection::new(task, SimParams::default()).unwrap();
        let mut tt = Trainer::new(xfer::sim::Task::Sumo(task).key(), SimParams::default(), DqnConfig::default(), 1);
        for _ in 0..300 {
            tt.iterate(&mut env).unwrap();
        }
        let s = Instant::now();
        for _ in 0..700 {
            tt.iterate(&mut env).unwrap();
        }
        println!("| training iterations/s on {task} (iterations 300–1000) | {:.0} |", 700.0 / s.elapsed().as_secs_f64());
    }
    drop(env);

    let one = spawn_children(1, 3000);
    let two = spawn_children(2, 3000);
    let single = one[0].0;
    let pair: f64 = two.iter().map(|r| r.0).sum();
    let rss = one.iter().chain(&two).map(|r| r.1).fold(0.0, f64::max);
    println!("| one training process on right, iterations/s | {single:.0} |");
    println!("| two side by side, iterations/s together | {pair:.0} ({:.2}×) |", pair / single);
    println!("| peak RSS of a training process (3200 iterations, replay up to 100k) | {rss:.0} MB |");
}
