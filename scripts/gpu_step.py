#!/usr/bin/env python3
"""Would `dqn.device: cuda` pay? The paper's gradient step on a GPU, from PyTorch.

xfer's `backend: tch` step is this step in libtorch: batch 60 of 3x18x26 grids,
forward, gather, MSE, backward, RMSProp (lr 5e-4, alpha 0.95, eps 0.01). On a GPU
it would also pay, every step, for the batch's upload (the replay and the
episodes stay on the CPU) and for the download of the weights and the RMSProp
state, which the decision path and the checkpoints read from the run's vectors.
This script times, in one run, the medians of:

  cpu          the step on the CPU, one thread (the bench's PyTorch eager figure)
  cuda         the step on the GPU, batch already there, synchronised
  cuda+copies  the step as xfer would take it: upload, step, download of the
               weights and the state, synchronised

and prints one Markdown table. It needs only PyTorch, so it runs on a device
machine's own Python (no Rust build, no SUMO): `python3 scripts/gpu_step.py`.
Without a GPU it prints the CPU figure and says so. About a minute.
"""
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class Q(nn.Module):
    def __init__(s):
        super().__init__()
        s.conv1 = nn.Conv2d(3, 32, 6, 2)
        s.conv2 = nn.Conv2d(32, 64, 3, 2)
        s.fc = nn.Linear(960, 100)
        s.out = nn.Linear(100, 5)

    def forward(s, x):
        x = F.leaky_relu(s.conv1(x))
        x = F.leaky_relu(s.conv2(x))
        return s.out(F.leaky_relu(s.fc(x.flatten(1))))


def grid(g):
    x = torch.zeros(3, 18, 26)
    for _ in range(4):
        r, c = int(torch.randint(18, (), generator=g)), int(torch.randint(26, (), generator=g))
        x[0, r, c] = 1.0
        x[1, r, c] = float(torch.rand((), generator=g))
        x[2, r, c] = 0.5
    return x


def median(f, n, sync):
    ts = []
    for _ in range(n):
        s = time.perf_counter()
        f()
        sync()
        ts.append((time.perf_counter() - s) * 1e6)
    return sorted(ts)[len(ts) // 2]


def bench(device, copies, n):
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    net = Q().to(device)
    opt = torch.optim.RMSprop(net.parameters(), lr=5e-4, alpha=0.95, eps=0.01)
    xb_host = torch.stack([grid(g) for _ in range(60)])
    a_host = torch.randint(5, (60, 1), generator=g)
    t_host = torch.rand(60, 1, generator=g)
    if device.type == "cuda":
        xb_host, a_host, t_host = xb_host.pin_memory(), a_host.pin_memory(), t_host.pin_memory()
        sync = torch.cuda.synchronize
    else:
        sync = lambda: None  # noqa: E731
    xb, a, t = xb_host.to(device), a_host.to(device), t_host.to(device)
    params = list(net.parameters())
    pinned = device.type == "cuda"
    host_w = [torch.empty(p.shape, pin_memory=pinned) for p in params]
    host_s = [torch.empty(p.shape, pin_memory=pinned) for p in params]

    def step():
        if copies:
            x, ac, tg = xb_host.to(device, non_blocking=True), a_host.to(device, non_blocking=True), t_host.to(device, non_blocking=True)
        else:
            x, ac, tg = xb, a, t
        q = net(x).gather(1, ac)
        loss = ((q - tg) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if copies:
            for p, w, sq in zip(params, host_w, host_s):
                w.copy_(p.detach(), non_blocking=True)
                sq.copy_(opt.state[p]["square_avg"], non_blocking=True)

    median(step, 50, sync)
    return median(step, n, sync)


def main():
    torch.set_num_threads(1)
    rows = [("cpu, 1 thread", bench(torch.device("cpu"), False, 600))]
    if torch.cuda.is_available():
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True
        name = torch.cuda.get_device_name(0)
        rows.append((f"cuda ({name})", bench(torch.device("cuda"), False, 2000)))
        rows.append((f"cuda + upload + weights and state back ({name})", bench(torch.device("cuda"), True, 2000)))
    cpu = rows[0][1]
    print(f"PyTorch {torch.__version__}, batch 60, median µs per gradient step")
    print("| where | µs | / cpu |")
    print("|---|---|---|")
    for what, us in rows:
        print(f"| {what} | {us:.0f} | {us / cpu:.2f} |")
    if not torch.cuda.is_available():
        print("no CUDA device visible: only the CPU figure", file=sys.stderr)


if __name__ == "__main__":
    main()
