"""Scale: N simulated snippets through ``labelformer autolabel`` on local Ray, memory and throughput.

    python benchmarks/scale.py [--sizes 50 500] [--duration-s 2] [--workers 1 2] [--root out/bench/scale]

Simulates max(sizes) snippets once (``--duration-s`` each; the 15 s default of the product makes
500 snippets a ~4 h run on 2 cores, so the default here is 2 s snippets: the same pipeline, 20
sweeps each), then runs the job as a subprocess on the first N of them for each N, sampling the
memory of the whole process tree (driver, GCS, raylet, every worker) every 0.5 s. Memory is the
sum of PSS (proportional set size: a page shared by k processes counts 1/k to each, so Ray's
shared-memory object store is counted once), and RSS beside it. Prints snippets per minute, peak
PSS (split into the object store's mapping, which fills up to its cap, and the rest) / RSS, the peak
PSS of each run's second half over its first (> 1: memory still growing at the end), the ratio
peak(largest) / peak(smallest) (target <= 1.2: nothing kept per snippet), each kind of process's
own peak PSS (the driver, each actor class, raylet, ...: which one grows with the run), and
for ``--workers``: the job on w cores (CPU affinity {0..w-1}, ``ray.num_cpus=w``, w detect actors
and one refine actor: detection is the larger stage) on the smallest N, 1 against 2 (target ratio
>= 1.8), with each kind of process's CPU seconds and the share of the core-seconds used.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from labelformer_core.io import list_logs
from workflows.ray_env import RayConfig
from workflows.simulate import SimulateConfig, run_simulate


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            tree.setdefault(ppid, []).append(int(entry))
    return tree


def _pss_mb(pid: int) -> tuple[float, float, float]:
    """(PSS, PSS of Ray's shared-memory object store mapping, RSS) of one process, in MB."""
    pss = store = rss = 0.0
    in_store = False
    for line in Path(f"/proc/{pid}/smaps").read_text().splitlines():
        if line[:1] in "0123456789abcdef" and "-" in line.split(" ", 1)[0]:  # a mapping's header
            in_store = "/dev/shm/plasma" in line
        elif line.startswith("Pss:"):
            kb = int(line.split()[1]) / 1024
            pss += kb
            store += kb if in_store else 0.0
        elif line.startswith("Rss:"):
            rss += int(line.split()[1]) / 1024
    return pss, store, rss


def _role(pid: int, root_pid: int) -> str:
    """What a process of the tree is: the job's driver, a Ray worker by its title (``ray::...``, an
    actor's class), or the program's name (raylet, gcs_server, ...)."""
    if pid == root_pid:
        return "driver"
    argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    name = argv[0].decode(errors="replace").split(" ")[0]
    if name.startswith("ray::"):  # the title names the method running too: "ray::MapWorker(...).submit"
        return name.split(").")[0] + ")" if ")." in name else name
    return Path(name).name


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds a process has used so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def sample_tree(
    root_pid: int,
) -> tuple[float, float, float, dict[str, float], dict[int, tuple[str, float]]]:
    """(PSS, object-store PSS, RSS) in MB summed over ``root_pid`` and all its descendants, the
    PSS by process role (``_role``), and each process's (role, CPU seconds so far)."""
    tree, todo, total, roles, cpu = _children(), [root_pid], [0.0, 0.0, 0.0], {}, {}
    while todo:
        pid = todo.pop()
        todo.extend(tree.get(pid, []))
        try:
            mem, role, cpu_s = _pss_mb(pid), _role(pid, root_pid), _cpu_s(pid)
        except (OSError, ValueError, IndexError):  # the process ended meanwhile
            continue
        for k, v in enumerate(mem):
            total[k] += v
        roles[role] = roles.get(role, 0.0) + mem[0]
        cpu[pid] = (role, cpu_s)
    return total[0], total[1], total[2], roles, cpu


def run_job(args: list[str], cores: set[int] | None) -> dict:
    """Run ``labelformer autolabel args`` (optionally pinned to ``cores``), sampling its tree's memory
    every 0.5 s. Besides the peaks, the peak PSS of the run's second half against its first: a job
    that keeps per-snippet state grows through the run, a bounded one levels off."""
    samples: list[tuple[float, float, float, float]] = []  # (t, PSS, store PSS, RSS)
    by_role: dict[str, float] = {}  # each role's peak PSS over the run
    cpu_by_pid: dict[int, tuple[str, float]] = {}  # each process's role and CPU seconds, last seen
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "jobs.autolabel", "--log-level", "WARNING", *args],
        preexec_fn=(lambda: os.sched_setaffinity(0, cores)) if cores else None,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )

    def sample() -> None:
        while proc.poll() is None:
            pss, store, rss, roles, cpu = sample_tree(proc.pid)
            cpu_by_pid.update(cpu)
            samples.append((time.perf_counter() - t0, pss, store, rss))
            for role, mb in roles.items():
                by_role[role] = max(by_role.get(role, 0.0), mb)
            time.sleep(0.5)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, err = proc.communicate()
    wall = time.perf_counter() - t0
    sampler.join()
    if proc.returncode != 0:
        raise RuntimeError(f"autolabel {' '.join(args)} exited {proc.returncode}:\n{err[-3000:]}")
    cpu_by_role: dict[str, float] = {}
    for role, cpu_s in cpu_by_pid.values():
        cpu_by_role[role] = cpu_by_role.get(role, 0.0) + cpu_s
    first = [s[1] for s in samples if s[0] < wall / 2] or [0.0]
    second = [s[1] for s in samples if s[0] >= wall / 2] or [0.0]
    return {
        "wall_s": wall,
        "peak_pss_mb": max(s[1] for s in samples),
        "peak_store_pss_mb": max(s[2] for s in samples),
        "peak_private_pss_mb": max(s[1] - s[2] for s in samples),
        "peak_rss_mb": max(s[3] for s in samples),
        "half_ratio": max(second) / max(max(first), 1e-9),
        "peak_pss_by_role_mb": by_role,
        "cpu_s_by_role": cpu_by_role,  # up to the last sample (0.5 s before the end at most)
    }


def subset(root: Path, logs: list[str], n: int) -> Path:
    """A folder of symlinks to the first ``n`` logs (list_logs follows symlinked logs)."""
    folder = root / f"first{n}"
    folder.mkdir(parents=True, exist_ok=True)
    for log_id in logs[:n]:
        link = folder / log_id
        if not link.exists():
            link.symlink_to((root / "snippets" / log_id).resolve(), target_is_directory=True)
    return folder


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 500])
    ap.add_argument("--duration-s", type=float, default=2.0)
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--root", default="out/bench/scale")
    ap.add_argument("--seed", type=int, default=20000)
    args = ap.parse_args()
    root = Path(args.root)
    data = root / "snippets"
    need = max(args.sizes)
    if not data.is_dir() or len(list_logs(str(data))) < need:
        run_simulate(
            SimulateConfig(
                output=str(data),
                num_snippets=need,
                seed=args.seed,
                duration_s=args.duration_s,
                ray=RayConfig(),
            )
        )
    logs = list_logs(str(data))
    results = {}
    for n in sorted(args.sizes):
        out = root / f"out{n}"
        subprocess.run(["rm", "-rf", str(out)], check=True)  # a fresh output: nothing skipped
        results[n] = run_job([f"input={subset(root, logs, n)}", f"output={out}"], None)
        r = results[n]
        print(
            f"{n} snippets of {args.duration_s:g} s: {r['wall_s']:.1f} s wall, "
            f"{n / r['wall_s'] * 60:.1f} snippets/min, peak PSS {r['peak_pss_mb']:.0f} MB "
            f"(object store {r['peak_store_pss_mb']:.0f} MB, the rest {r['peak_private_pss_mb']:.0f} MB; "
            f"RSS {r['peak_rss_mb']:.0f} MB); peak PSS second half / first half of the run "
            f"{r['half_ratio']:.3f}",
            flush=True,
        )
    for n, r in results.items():  # which process grows with the run's length
        roles = sorted(r["peak_pss_by_role_mb"].items(), key=lambda kv: -kv[1])
        print(f"  {n}: peak PSS by process, MB: " + ", ".join(f"{k} {v:.0f}" for k, v in roles[:8]))
    lo, hi = min(args.sizes), max(args.sizes)
    if lo != hi:
        print(
            f"peak PSS ratio {hi}/{lo}: {results[hi]['peak_pss_mb'] / results[lo]['peak_pss_mb']:.3f} "
            f"(without the object store "
            f"{results[hi]['peak_private_pss_mb'] / results[lo]['peak_private_pss_mb']:.3f}; "
            f"RSS {results[hi]['peak_rss_mb'] / results[lo]['peak_rss_mb']:.3f})"
        )
    walls = {}
    for w in args.workers:
        out = root / f"workers{w}"
        subprocess.run(["rm", "-rf", str(out)], check=True)
        job = [
            f"input={subset(root, logs, lo)}",
            f"output={out}",
            f"ray.num_cpus={w}",
            f"detect.num_actors={w}",
        ]
        r = run_job(job, set(range(w)))
        walls[w] = r["wall_s"]
        cpu = sorted(r["cpu_s_by_role"].items(), key=lambda kv: -kv[1])
        print(
            f"{w} core(s), {lo} snippets: {walls[w]:.1f} s wall, {lo / walls[w] * 60:.1f} snippets/min; "
            f"CPU s by process: "
            + ", ".join(f"{k} {v:.1f}" for k, v in cpu[:8])
            + f"; all {sum(v for _, v in cpu):.1f} of {w * walls[w]:.1f} core-s",
            flush=True,
        )
    if 1 in walls and 2 in walls:
        print(f"throughput ratio 2 cores / 1 core: {walls[1] / walls[2]:.3f}")


if __name__ == "__main__":
    main()
