#!/usr/bin/env bash
# Per-job overhead of the Slurm executor on a private local cluster
# (scripts/slurm_cluster.sh): N trivial jobs (one training iteration each),
# submission to start and end to ingested, from the submissions and attempts
# tables and Slurm's job-completion log.
#   ./scripts/bench_slurm.sh [N]      (default 100)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
n="${1:-100}"
source "$here/scripts/setup.sh"
cargo build --release --quiet --manifest-path "$here/Cargo.toml" --bins
work="$(mktemp -d)"
trap '"$here/scripts/slurm_cluster.sh" stop "$work/cluster"; rm -rf "$work"' EXIT
eval "$("$here/scripts/slurm_cluster.sh" start "$work/cluster")"
seeds=$(python3 -c "print(', '.join(str(i) for i in range($n)))")
cat > "$work/spec.yaml" <<YAML
seeds: [$seeds]
checkpoints: $work/ck
defaults:
  dqn: { eval_every: 0, replay_capacity: 100 }
stages:
  trivial:
    train: { task: right, iterations: 1, checkpoint_every: 1 }
YAML
cd "$work"
start=$(date +%s.%N)
"$here/target/release/xfer" run spec.yaml --db bench.sqlite --executor slurm --poll 1 > /dev/null 2> run.log
end=$(date +%s.%N)
"$here/target/release/xfer" sql "SELECT s.slurm_id, s.submitted_at, a.finished_at FROM submissions s JOIN attempts a ON a.job_id = s.job_id" --db bench.sqlite --csv > times.csv
python3 - "$start" "$end" "$n" "$work/cluster/log/jobcomp.txt" times.csv <<'PY'
import csv, re, sys, datetime
start, end, n, comp, times = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
def ts(s):
    return datetime.datetime.strptime(s, "%Y-%m-%dT%H:%M:%S").timestamp()
slurm = {}
for line in open(comp):
    f = dict(re.findall(r"(\w+)=(\S+)", line))
    if "JobId" in f and f.get("JobState") == "COMPLETED":
        slurm[int(f["JobId"])] = (ts(f["StartTime"]), ts(f["EndTime"]))
to_start, to_ingest, runtime = [], [], []
for row in csv.DictReader(open(times)):
    s, e = slurm[int(row["slurm_id"])]
    to_start.append((s, s - float(row["submitted_at"])))
    to_ingest.append(float(row["finished_at"]) - e)
    runtime.append(e - s)
mean = lambda xs: sum(xs) / len(xs)
slots = 2 * __import__("os").cpu_count()  # two simulated nodes, CPUs=nproc each, one CPU a job
first = [d for _, d in sorted(to_start)[:slots]]  # jobs that found a free slot at once
wall = end - start
print(f"| {n} trivial jobs through Slurm (2 simulated nodes, {slots} slots, poll 1 s): sweep wall time | {wall:.1f} s |")
print(f"| mean time inside Slurm (StartTime to EndTime, 1 s resolution) | {mean(runtime):.2f} s |")
print(f"| submission to start, jobs that found a free slot | {mean(first):.2f} s |")
print(f"| end to ingested (mean) | {mean(to_ingest):.2f} s |")
print(f"| per-job overhead: wall x slots / jobs - time inside Slurm | {wall * slots / n - mean(runtime):.2f} s |")
PY
