"""``screwgraph campaign``: hundreds of randomized trials, resumable, on both cores or a Ray cluster, with a report.

Usage:
    screwgraph campaign --trials 500 --out results/campaign               # both cores, network prior
    screwgraph campaign --trials 500 --out results/campaign               # again: resumes where it stopped
    screwgraph campaign --trials 40 --workers 1 --prior none --out results/campaign-none
    screwgraph campaign --trials 500 --ray auto --out results/campaign    # on the Ray cluster at 'auto'
    screwgraph campaign --report-only --out results/campaign              # the report of what is there

Each trial (:mod:`~screwgraph.experiments.campaign_trials`: a function of the seed and its index) is run
by a local process pool (``--workers``, default both cores) or by Ray tasks (``--ray ADDRESS``; ``local``
starts Ray on this machine). Every finished trial is appended to ``trials.jsonl`` at once, so an
interrupted campaign loses only the trials in flight: the next run with the same ``--out`` skips the
indices already there (it refuses a folder whose trials came from another seed or prior). A progress
bar on stderr counts successes and failures and estimates the time left. At the end
(:mod:`~screwgraph.experiments.campaign_report`) ``report.md`` gives a table per kind and per row, the
failure taxonomy with every failed trial, the violations and the throughput; ``outcomes.png`` and
``failures.png`` the pictures; ``summary.json`` the numbers.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from screwgraph.errors import InputError

TRIALS_FILE = "trials.jsonl"


def read_records(out: Path) -> list[dict]:
    """The records already in ``out/trials.jsonl`` (a last line cut short by an interruption is dropped)."""
    path = Path(out) / TRIALS_FILE
    if not path.is_file():
        return []
    records = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return records


def _check_same_campaign(records: list[dict], seed: int, prior: str, grasp: str, foreign: bool, out: Path,
                         tilt_flaps: bool = False, stand_again: bool = True, push_flaps: bool = True) -> None:
    """Every stored trial must be the trial this campaign would run at its index (same seed, prior, grasp,
    foreign objects on or off, the same packages installed)."""
    from screwgraph.experiments.campaign_trials import campaign_trial

    for r in records:
        spec = r.get("spec", {})
        if spec != campaign_trial(seed, r["index"], prior, grasp, foreign, tilt_flaps, stand_again, push_flaps):
            raise InputError(f"{out / TRIALS_FILE} holds trials of another campaign (trial {r['index']}: seed "
                             f"{spec.get('seed')}, prior {spec.get('prior')!r}, grasp {spec.get('grasp')!r}, "
                             f"{spec.get('source')}, tilt_flaps {bool(spec.get('tilt_flaps', False))}, stand_again "
                             f"{bool(spec.get('stand_again', True))}, push_flaps {bool(spec.get('push_flaps', True))}); "
                             "use another --out, or the same --seed, --prior, --grasp and --no-foreign (and "
                             "--tilt-flaps, --no-stand-again and --no-push-flaps or not), with the same "
                             "object packages installed, to resume it")


def _end_with_newline(path: Path) -> None:
    """Cut a last line that an interruption left without its newline, so that appending starts a new line."""
    if not path.is_file():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[:data.rfind(b"\n") + 1])


class ProgressBar:
    """``[#####.....] 120/500  ok 117  failed 3  2.4 trials/min  about 2 h 38 min left`` on stderr."""

    def __init__(self, total: int, done: int, ok: int, stream=sys.stderr, width: int = 30):
        self.total, self.done, self.ok, self.stream, self.width = total, done, ok, stream, width
        self.start, self.started_at = time.perf_counter(), done
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, record: dict) -> None:
        self.done += 1
        self.ok += bool(record.get("success"))
        self.draw(record)

    def rate_per_min(self) -> float:
        elapsed = time.perf_counter() - self.start
        return 60.0 * (self.done - self.started_at) / elapsed if elapsed > 0 else 0.0

    def draw(self, record: dict | None = None) -> None:
        filled = int(self.width * self.done / max(self.total, 1))
        rate = self.rate_per_min()
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta = "" if left != left else f"  about {int(left // 60)} h {int(left % 60):02d} min left"
        last = "" if record is None else (f"  last: #{record['index']} {record['kind']} "
                                          f"{'ok' if record.get('success') else record.get('failure')}")
        line = (f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total}  ok {self.ok}  failed "
                f"{self.done - self.ok}  {rate:.1f} trials/min{eta}{last}")
        self.stream.write(("\r" + line.ljust(120)) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def run_local(specs: list[dict], workers: int, folder: str, on_record: Callable[[dict], None]) -> None:
    """Run the trials in a pool of ``workers`` processes (started fresh: each has its own MuJoCo and GL)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool
    from multiprocessing import get_context

    from screwgraph.experiments.campaign_trials import run_campaign_trial

    if workers == 1:
        for spec in specs:
            on_record(run_campaign_trial(spec, folder))
        return
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))
    try:
        futures = [pool.submit(run_campaign_trial, spec, folder) for spec in specs]
        for future in as_completed(futures):
            on_record(future.result())
    except BrokenProcessPool as error:
        raise InputError(f"a worker process died ({error}); the trials finished so far are in {TRIALS_FILE}: run "
                         "the same command again to resume") from None
    finally:  # on an interruption too: drop the queued trials instead of waiting for them
        pool.shutdown(wait=True, cancel_futures=True)


def run_ray(specs: list[dict], address: str, folder: str, on_record: Callable[[dict], None]) -> dict:
    """Run the trials as Ray tasks (one CPU each) on the cluster at ``address`` (``local``: start one here)."""
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs the ray package: pip install 'ray>=2.9'") from None
    from screwgraph.experiments.campaign_trials import run_campaign_trial

    started_here = not ray.is_initialized()
    if started_here:
        env = {"env_vars": {k: os.environ[k] for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM") if k in os.environ}}
        ray.init(address=None if address == "local" else address, runtime_env=env, log_to_driver=False,
                 include_dashboard=False)
    try:
        remote = ray.remote(num_cpus=1)(run_campaign_trial)
        pending = [remote.remote(spec, folder) for spec in specs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            on_record(ray.get(ready[0]))
        return {"ray_cpus": float(ray.cluster_resources().get("CPU", 0.0))}
    finally:
        if started_here:
            ray.shutdown()


def run_campaign(trials: int, out: str | Path, seed: int = 0, prior: str = "network", grasp: str = "view",
                 workers: int | None = None, ray_address: str | None = None, foreign: bool = True,
                 progress: bool = True, indices: Iterable[int] | None = None, tilt_flaps: bool = False,
                 stand_again: bool = True, push_flaps: bool = True) -> dict:
    """Run (or resume) a campaign into ``out``; returns its summary (also written with the report).

    ``indices``: run only these trials of the campaign (e.g. to run some again after a fix) instead of
    ``range(trials)``. ``tilt_flaps``: every trial offers a flap's grasp turned from above
    (``TrialConfig.tilt_flaps``). ``stand_again`` False: no trial stands again after its opening left
    the workspace (``TrialConfig.stand_again``). ``push_flaps`` False: no trial lets go and pushes a flap
    on from above after its opening left the workspace (``TrialConfig.push_flaps``).
    """
    from screwgraph.experiments.campaign_report import write_report
    from screwgraph.experiments.campaign_trials import campaign_trial

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _end_with_newline(out / TRIALS_FILE)
    records = read_records(out)
    _check_same_campaign(records, seed, prior, grasp, foreign, out, tilt_flaps, stand_again, push_flaps)
    done = {r["index"] for r in records}
    wanted = list(range(trials) if indices is None else indices)
    specs = [campaign_trial(seed, i, prior, grasp, foreign, tilt_flaps, stand_again, push_flaps)
             for i in wanted if i not in done]
    workers = workers or min(2, os.cpu_count() or 1)
    done_wanted = [r for r in records if r["index"] in set(wanted)]
    bar = ProgressBar(len(wanted), len(done_wanted), sum(bool(r.get("success")) for r in done_wanted)) \
        if progress else None
    run = {"workers": workers if ray_address is None else None, "ray": ray_address, "new_trials": len(specs)}
    with (out / TRIALS_FILE).open("a", encoding="utf-8") as sink:
        def on_record(record: dict) -> None:
            sink.write(json.dumps(record) + "\n")
            sink.flush()
            records.append(record)
            if bar is not None:
                bar.update(record)

        start = time.perf_counter()
        if specs:
            if ray_address is None:
                run_local(specs, workers, str(out), on_record)
            else:
                run.update(run_ray(specs, ray_address, str(out), on_record))
        run["wall_s"] = time.perf_counter() - start
    if bar is not None:
        bar.close()
    run["trials_per_min"] = 60.0 * len(specs) / run["wall_s"] if specs and run["wall_s"] > 0 else None
    meta = {"seed": seed, "prior": prior, "grasp": grasp, "trials": trials, "runs": _runs(out, run)}
    return write_report(sorted(records, key=lambda r: r["index"]), out, meta)


def _runs(out: Path, run: dict) -> list[dict]:
    """Every run of this campaign folder so far (throughput per run), this one appended."""
    path = out / "runs.json"
    runs = json.loads(path.read_text()) if path.is_file() else []
    if run["new_trials"]:
        runs.append(run)
        path.write_text(json.dumps(runs, indent=1))
    return runs


def add_parser(sub) -> None:
    from screwgraph.control.prior_source import PRIOR_SOURCES

    p = sub.add_parser("campaign", help="hundreds of randomized trials (resumable), with a report",
                       description="Randomized closed-loop trials: procedural cabinets of every front kind in every "
                                   "row, other projects' objects, random placement; the mobile base chooses where to "
                                   "stand. Resumes from --out.")
    p.add_argument("--trials", type=int, default=500, help="how many trials (default 500)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--prior", choices=PRIOR_SOURCES, default="network", help="the starting guess (default network)")
    p.add_argument("--grasp", choices=("view", "site"), default="view",
                   help="where the robot grasps: from the camera's view (default) or at the handle site")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: both cores)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the trials as Ray tasks on this cluster ('local': start Ray on this machine)")
    p.add_argument("--no-foreign", action="store_true", help="only procedural cabinets, no other projects' objects")
    p.add_argument("--tilt-flaps", action="store_true",
                   help="offer a flap's grasp turned from above against its opening (off by default; "
                        "docs/campaign.md, fifth round)")
    p.add_argument("--no-stand-again", action="store_true",
                   help="no second stance after an opening that left the workspace (on by default)")
    p.add_argument("--no-push-flaps", action="store_true",
                   help="no push from above to finish a flap whose opening left the workspace (on by default)")
    p.add_argument("--report-only", action="store_true",
                   help="write the report of the trials already in --out (all of them; --trials is ignored)")
    p.add_argument("--out", default="results/campaign", help="folder for trials.jsonl, report.md and the plots")


def run_from_args(args) -> int:
    from screwgraph.experiments.campaign_report import write_report

    if args.trials < 1:
        raise InputError(f"--trials must be at least 1; got {args.trials}")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1; got {args.workers}")
    if args.report_only:
        records = read_records(Path(args.out))
        if not records:
            raise InputError(f"no trials in {Path(args.out) / TRIALS_FILE} to report on")
        spec = records[0]["spec"]
        summary = write_report(sorted(records, key=lambda r: r["index"]), Path(args.out),
                               {"seed": spec["seed"], "prior": spec["prior"], "grasp": spec["grasp"],
                                "trials": len(records), "runs": _runs(Path(args.out), {"new_trials": 0})})
    else:
        summary = run_campaign(args.trials, args.out, args.seed, args.prior, args.grasp, args.workers, args.ray,
                               foreign=not args.no_foreign, tilt_flaps=args.tilt_flaps,
                               stand_again=not args.no_stand_again, push_flaps=not args.no_push_flaps)
    print(summary["headline"])
    print(f"wrote {Path(args.out) / 'report.md'}, outcomes.png, failures.png and summary.json")
    return 0
