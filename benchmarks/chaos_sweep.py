"""Chaos test of sweeps: a smoke sweep on Ray whose driver and trial workers are SIGKILLed
at random moments, rerun after each driver kill, loses no completed mission and ends with
the uninterrupted sweep's metrics.csv in every trial, leaving no temporary file, stray
worker or Ray session folder behind.

    .venv/bin/python benchmarks/chaos_sweep.py [--trials 8] [--kills 100] [--seed 0]
        [--missions 2] [--work DIR] [--node-kills 0]

Not part of ``make test`` (100 kills of an 8-trial smoke sweep take about an hour on a
2-core CPU); run it in the background::

    nohup .venv/bin/python benchmarks/chaos_sweep.py > chaos.log 2>&1 &

What it does, every sweep driver in its own subprocess with a cache of its own (under
``--work``):

1. the sweep uninterrupted (``--trials`` smoke campaigns of ``--missions`` missions: the
   planners coverage and frontier crossed with seeds, one CPU each): the reference, and T,
   its wall time; a second uninterrupted run must give the same metrics (else a comparison
   after kills would mean nothing);
2. rounds, each a fresh sweep folder, until ``--kills`` kills have been made: the driver is
   started; after a delay drawn uniformly from [0, T/2) (seeded) either the driver (one
   kill in two) or one of its running trial workers (``ray::_run_trial``) is SIGKILLed; a
   killed driver is rerun, as a user would; a killed worker is retried by Ray (a trial
   whose worker died more often than Ray retries fails, and the driver, once it ends, is
   rerun too); the round ends when a driver finishes every trial;
3. at every kill the completed missions of every trial (state.json) are read just before
   and just after it, and at every later look: a count that goes down is a lost mission;
   each kill is filed under the phase its trial (or, for a driver, the trials) was in
   (status.json: flying, labelling, training, re-fusing, evaluating; "report" once every
   trial is done and the driver writes results.csv and the report);
4. at the end of a round every trial's metrics.csv must equal the reference byte for
   byte, and the folder may hold no temporary file (``.*.tmp``); 15 s after a driver
   kill, none of its trial workers may still run (they watch their driver); at the end no
   Ray session folder made by these drivers may be left in the system temp directory.

It prints one line per round and the totals; the exit code is 1 if any check failed.

Resumable: after the uninterrupted runs and after every finished round the counts so far,
the seeded draws' state and the reference are kept in ``--work`` (``progress.json``).
Rerunning the command with the same ``--work`` (and the same ``--trials``, ``--missions``
and ``--seed``) goes on after the last finished round; a round cut short (this script
killed, or the machine's session ended) is run again from its start, after the Ray
instance its driver left is ended as the next driver would end it, and its kills are not
counted twice. ``--kills`` and ``--node-kills`` may be raised on a rerun. (In the node
rounds the cluster is this script's own: stopped there, its processes stay until ``ray
stop --force``.)

With ``--node-kills N`` it then runs rounds on a local multi-node
``ray.cluster_utils.Cluster`` (a head node without CPUs and two worker nodes of one CPU,
the driver connected by ``--address``) and removes a random worker node without grace N
times at random moments, its raylet and every worker on it dying at once, a fresh node
joining each time; the same checks hold (missions lost, metrics differing, temporary
files). These processes are the cluster's nodes on one machine, not separate machines.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import psutil

from sim3d.files import write_atomic

ROOT = Path(__file__).resolve().parents[1]
DRIVER_KILL_CHANCE = 0.5
PROGRESS = "progress.json"
STRAY_GRACE_S = 15.0


def spec_text(trials: int, missions: int) -> str:
    """A smoke sweep of ``trials`` campaigns: coverage and frontier crossed with seeds."""
    seeds = list(range((trials + 1) // 2))
    planners = '"coverage", "frontier"' if trials > 1 else '"frontier"'
    return (
        'preset = "smoke"\ncpus_per_trial = 1\n'
        f"[set]\nmissions = {missions}\n"
        f"[grid]\nplanner = [{planners}]\nseed = {seeds}\n"
    )


def sweep_cmd(spec: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "semial", "sweep", str(spec), "--out", str(out)]


def trial_dirs(out: Path) -> list[Path]:
    return sorted(p for p in out.iterdir() if (p / "config.toml").is_file()) if out.is_dir() else []


def counts(out: Path) -> dict[str, int]:
    """Completed missions per trial (state.json); raises when one is unreadable."""
    found = {}
    for trial in trial_dirs(out):
        state = trial / "state.json"
        found[trial.name] = len(json.loads(state.read_text())["missions"]) if state.is_file() else 0
    return found


def phases(out: Path, names: list[str] | None = None) -> list[str]:
    """The phases status.json names for the trials ``names`` (all unfinished ones)."""
    seen = []
    for trial in trial_dirs(out):
        if names is not None and trial.name not in names:
            continue
        try:
            status = json.loads((trial / "status.json").read_text())
        except (OSError, ValueError):
            continue
        if status.get("phase") not in (None, "finished"):
            seen.append(status["phase"])
    return seen


def workers(driver: psutil.Process) -> list[psutil.Process]:
    """The driver's trial workers now running a trial (``ray::_run_trial``)."""
    found = []
    try:
        for p in driver.children(recursive=True):
            try:
                if "_run_trial" in " ".join(p.cmdline()):
                    found.append(p)
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
    except psutil.NoSuchProcess:
        pass
    return found


def folder_of(worker: psutil.Process, out: Path) -> str | None:
    """The trial folder a worker holds open (its lock is an open descriptor of the folder
    itself, which psutil's open_files leaves out), if any."""
    try:
        for fd in Path(f"/proc/{worker.pid}/fd").iterdir():
            try:
                target = Path(os.readlink(fd))
            except OSError:
                continue
            if target.parent == out:
                return target.name
    except OSError:
        pass
    return None


def leftovers(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob(".*.tmp"))


def ray_sessions() -> set[Path]:
    return set((Path(tempfile.gettempdir()) / "ray").glob("session_2*"))


class Chaos:
    """The checks and counts of every round."""

    def __init__(self, args, env: dict, reference: Path, window_s: float) -> None:
        self.args, self.env, self.reference, self.window_s = args, env, reference, window_s
        self.rng = random.Random(args.seed)
        self.kills: Counter = Counter()  # ("driver" | "worker" | "node", phase) -> count
        self.lost = 0
        self.problems: list[str] = []
        self.strays = 0
        self.differing = 0
        self.trials_checked = 0
        self.left: list[str] = []
        self.rounds = 0  # finished rounds of worker and driver kills
        self.node_rounds = 0  # finished rounds of node kills

    # --- progress kept between runs of the script ------------------------------------------
    COUNTS = (
        "rounds",
        "node_rounds",
        "lost",
        "problems",
        "strays",
        "differing",
        "trials_checked",
        "left",
    )
    """The plain attributes a rerun takes back as they are (besides kills and the draws)."""

    def state(self) -> dict:
        """Everything a rerun needs to go on after the last finished round."""
        version, internal, gauss = self.rng.getstate()
        return {
            **{name: getattr(self, name) for name in self.COUNTS},
            "kills": [[kind, phase, n] for (kind, phase), n in sorted(self.kills.items())],
            "rng": [version, list(internal), gauss],
        }

    def restore(self, state: dict) -> None:
        """Take back :meth:`state`."""
        for name in self.COUNTS:
            setattr(self, name, state[name])
        self.kills = Counter({(kind, phase): n for kind, phase, n in state["kills"]})
        version, internal, gauss = state["rng"]
        self.rng.setstate((version, tuple(internal), gauss))

    def look(self, out: Path, best: dict[str, int]) -> None:
        """Read the mission counts; a count below the best seen so far is a lost mission."""
        try:
            now = counts(out)
        except (ValueError, KeyError) as err:
            self.problems.append(f"state.json unreadable: {err}")
            return
        for name, n in now.items():
            if n < best.get(name, 0):
                self.lost += best[name] - n
                self.problems.append(f"{name}: {best[name]} missions completed, then {n}")
            best[name] = max(n, best.get(name, 0))

    def start_driver(self, cmd: list[str]) -> tuple[subprocess.Popen, Path]:
        """Start a sweep driver; its live table goes to a file (a pipe nobody reads would
        fill up and stop the driver in a long round) -> (process, that file)."""
        log = self.args.work / "driver.log"
        with open(log, "w") as stderr:
            proc = subprocess.Popen(cmd, env=self.env, stdout=subprocess.DEVNULL, stderr=stderr)
        return proc, log

    def round(self, index: int, spec: Path) -> None:
        out = self.args.work / f"round_{index:02d}"
        drop_cut_round(out)
        best: dict[str, int] = {}
        drivers = 0
        made = 0
        while True:
            drivers += 1
            made_before = made
            proc, log = self.start_driver(sweep_cmd(spec, out))
            driver = psutil.Process(proc.pid)
            kill_at = time.perf_counter() + self.rng.uniform(0.0, self.window_s / 2)
            target = "driver" if self.rng.random() < DRIVER_KILL_CHANCE else "worker"
            while proc.poll() is None:
                self.look(out, best)
                if self.total() < self.args.kills and time.perf_counter() >= kill_at:
                    if self.kill(proc, driver, target, out, best):
                        made += 1
                        if target == "driver":
                            break
                    kill_at = time.perf_counter() + self.rng.uniform(0.0, self.window_s / 2)
                    target = "driver" if self.rng.random() < DRIVER_KILL_CHANCE else "worker"
                time.sleep(0.05)
            proc.wait()
            self.look(out, best)
            if proc.returncode == 0:
                break
            if made == made_before:  # it failed by itself, not by a kill: nothing to rerun
                raise SystemExit(f"the sweep failed unkilled:\n{log.read_text()[-3000:]}")
        self.finish_round(f"round {index}", out, made, drivers)

    def node_round(self, index: int, spec: Path, cluster, nodes: list) -> None:
        """A round on a multi-node ``ray.cluster_utils.Cluster``: the driver, connected by
        address, runs the sweep on the worker nodes while whole worker nodes are killed at
        random moments (their raylet and every worker on them, as when a machine of a
        cluster dies) and a fresh node joins for each; Ray retries the trials that were
        on it, which resume at their last completed mission."""
        out = self.args.work / f"nodes_{index:02d}"
        drop_cut_round(out)
        best: dict[str, int] = {}
        drivers = 0
        made = 0
        while True:
            drivers += 1
            made_before = made
            proc, log = self.start_driver([*sweep_cmd(spec, out), "--address", cluster.address])
            kill_at = time.perf_counter() + self.rng.uniform(0.0, self.window_s / 2)
            while proc.poll() is None:
                self.look(out, best)
                if self.node_kills() < self.args.node_kills and time.perf_counter() >= kill_at:
                    phase = "+".join(sorted(set(phases(out)))) or "starting"
                    victim = self.rng.choice(nodes)
                    cluster.remove_node(victim, allow_graceful=False)
                    nodes.remove(victim)
                    nodes.append(cluster.add_node(num_cpus=1))
                    self.kills[("node", phase)] += 1
                    made += 1
                    self.look(out, best)
                    kill_at = time.perf_counter() + self.rng.uniform(0.0, self.window_s / 2)
                time.sleep(0.05)
            self.look(out, best)
            if proc.returncode == 0:
                break
            if made == made_before:
                raise SystemExit(f"the sweep failed unkilled:\n{log.read_text()[-3000:]}")
        self.finish_round(f"node round {index}", out, made, drivers)

    def node_kills(self) -> int:
        return sum(n for (kind, _), n in self.kills.items() if kind == "node")

    def finish_round(self, title: str, out: Path, made: int, drivers: int) -> None:
        """Compare every trial's metrics.csv with the reference, count temporary files left,
        print the round's line and remove its folder."""
        differing = [
            t.name
            for t in trial_dirs(out)
            if (t / "metrics.csv").read_bytes()
            != (self.reference / t.name / "metrics.csv").read_bytes()
        ]
        self.differing += len(differing)
        self.trials_checked += len(trial_dirs(out))
        self.left += [f"{out.name}/{p}" for p in leftovers(out)]
        print(
            f"{title}: {made} kill(s), {drivers} driver run(s); "
            f"{len(trial_dirs(out))} trials, metrics differing: {differing or 0}; "
            f"temporary files left: {len(leftovers(out))}; so far {sum(self.kills.values())} "
            f"kills, {self.lost} missions lost, {self.strays} stray workers",
            flush=True,
        )
        shutil.rmtree(out)

    def total(self) -> int:
        return sum(n for (kind, _), n in self.kills.items() if kind != "node")

    def kill(self, proc, driver, target: str, out: Path, best: dict[str, int]) -> bool:
        """SIGKILL the driver or one running trial worker; False when there was none to
        kill yet (the driver still starting Ray)."""
        if target == "worker":
            running = workers(driver)
            if not running:
                return False
            victim = self.rng.choice(running)
            name = folder_of(victim, out)
            phase = (phases(out, [name]) or ["starting"])[0] if name else "starting"
            self.look(out, best)
            try:
                victim.send_signal(signal.SIGKILL)
            except psutil.NoSuchProcess:
                return False
            self.kills[("worker", phase)] += 1
            self.look(out, best)
            return True
        running = workers(driver)
        done = all(n >= self.args.missions for n in best.values()) and len(best) == self.args.trials
        phase = "report" if done else "+".join(sorted(set(phases(out)))) or "starting"
        self.look(out, best)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        self.kills[("driver", phase)] += 1
        self.look(out, best)
        deadline = time.time() + STRAY_GRACE_S  # its workers end with it (watch_driver)
        while any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in running):
            if time.time() > deadline:
                self.strays += 1
                self.problems.append(f"a trial worker outlived its driver by {STRAY_GRACE_S} s")
                break
            time.sleep(0.2)
        return True


def drop_cut_round(out: Path) -> None:
    """Delete the folder of a round an earlier run of this script was stopped in, after
    ending the local Ray instance its driver left, as the next driver of that folder would
    (``semial.sweep.runner``): a stopped run of this script leaves nothing behind."""
    if not out.is_dir():
        return
    from semial.sweep.runner import _end_stale_instance

    _end_stale_instance(out)
    shutil.rmtree(out)


def save_progress(progress: Path, run: dict, chaos: Chaos) -> None:
    """Keep the run's setup (settings, T, whether two uninterrupted sweeps agreed, the Ray
    session folders there were before) and the counts after the last finished round."""
    write_atomic(progress, json.dumps({**run, "chaos": chaos.state()}, indent=1))


def run_node_rounds(chaos: Chaos, spec: Path, progress: Path, run: dict) -> None:
    """Node rounds on a local multi-node cluster: a head node without CPUs (it runs no
    trial, as a cluster's head often does) and two worker nodes of one CPU each."""
    from ray.cluster_utils import Cluster

    os.environ.update(chaos.env)  # the nodes' workers take the run's cache and threads
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    session = Path(cluster.head_node.get_session_dir_path())
    nodes = [cluster.add_node(num_cpus=1) for _ in range(2)]
    try:
        while chaos.node_kills() < chaos.args.node_kills:
            chaos.node_round(chaos.node_rounds, spec, cluster, nodes)
            chaos.node_rounds += 1
            save_progress(progress, run, chaos)
    finally:
        cluster.shutdown()
        shutil.rmtree(session, ignore_errors=True)  # the cluster is this script's


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=8, help="trials of the smoke sweep")
    parser.add_argument("--kills", type=int, default=100, help="SIGKILLs in all")
    parser.add_argument("--missions", type=int, default=2, help="missions per trial")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill moments")
    parser.add_argument("--work", type=Path, default=None, help="folder for sweeps and cache")
    parser.add_argument(
        "--node-kills",
        type=int,
        default=0,
        help="then kill this many whole worker nodes of a multi-node local Ray cluster",
    )
    args = parser.parse_args()
    args.work = (args.work or Path(tempfile.mkdtemp(prefix="semial-chaos-"))).absolute()
    args.work.mkdir(parents=True, exist_ok=True)
    env = dict(
        os.environ,
        OPENBLAS_NUM_THREADS="1",
        OMP_NUM_THREADS="1",
        SEMIAL_CACHE=str(args.work / "cache"),
        PYTHONPATH=str(ROOT),
    )
    spec = args.work / "spec.toml"
    progress = args.work / PROGRESS
    setup = {"trials": args.trials, "missions": args.missions, "seed": args.seed}
    print(f"work folder {args.work}; {args.trials} smoke trials of {args.missions} missions")
    reference = args.work / "reference"
    if progress.is_file():
        kept = json.loads(progress.read_text())
        if kept["setup"] != setup:
            raise SystemExit(
                f"{args.work} holds a chaos run of {kept['setup']}, not {setup}: "
                "rerun with those settings to go on, or give another --work"
            )
        run = {key: kept[key] for key in ("setup", "same", "window_s", "sessions")}
        same, window = run["same"], run["window_s"]
        sessions_before = {Path(p) for p in run["sessions"]}
        chaos = Chaos(args, env, reference, window)
        chaos.restore(kept["chaos"])
        print(
            f"going on after {chaos.rounds} round(s) and {chaos.node_rounds} node round(s): "
            f"{sum(chaos.kills.values())} kills so far; T = {window:.0f} s",
            flush=True,
        )
    else:
        spec.write_text(spec_text(args.trials, args.missions))
        sessions_before = ray_sessions()
        times = []
        for out in (args.work / "warmup", reference):
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            done = subprocess.run(sweep_cmd(spec, out), env=env, capture_output=True, text=True)
            if done.returncode != 0:
                raise SystemExit(f"uninterrupted sweep failed:\n{done.stderr[-3000:]}")
            times.append(time.perf_counter() - t0)
        same = all(
            (args.work / "warmup" / t.name / "metrics.csv").read_bytes()
            == (t / "metrics.csv").read_bytes()
            for t in trial_dirs(reference)
        )
        shutil.rmtree(args.work / "warmup")
        window = times[1]
        print(
            f"uninterrupted: {times[0]:.0f} s (building the caches), then {window:.0f} s (T); "
            f"two uninterrupted sweeps identical: {'yes' if same else 'NO'}",
            flush=True,
        )
        chaos = Chaos(args, env, reference, window)
        sessions = sorted(str(p) for p in sessions_before)
        run = {"setup": setup, "same": same, "window_s": window, "sessions": sessions}
        save_progress(progress, run, chaos)
    while chaos.total() < args.kills:
        chaos.round(chaos.rounds, spec)
        chaos.rounds += 1
        save_progress(progress, run, chaos)
    if args.node_kills:
        run_node_rounds(chaos, spec, progress, run)
    time.sleep(2.0)
    sessions_left = sorted(str(p) for p in ray_sessions() - sessions_before)
    by_kind = Counter(kind for kind, _ in chaos.kills.elements())
    by_phase = Counter(phase for _, phase in chaos.kills.elements())
    print(
        f"kills survived: {sum(by_kind.values())} ({by_kind['driver']} of drivers, "
        f"{by_kind['worker']} of trial workers, {by_kind['node']} of whole nodes); by phase: "
        + ", ".join(f"{p} {n}" for p, n in sorted(by_phase.items())),
        flush=True,
    )
    print(
        f"missions lost: {chaos.lost}; metrics differing: {chaos.differing}/"
        f"{chaos.trials_checked} trials; temporary files left: {len(chaos.left)}; "
        f"stray workers: {chaos.strays}; Ray session folders left: {len(sessions_left)}",
        flush=True,
    )
    for problem in chaos.problems:
        print(f"problem: {problem}", flush=True)
    ok = (
        same
        and chaos.lost == 0
        and chaos.differing == 0
        and not chaos.left
        and chaos.strays == 0
        and not sessions_left
        and not chaos.problems
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
