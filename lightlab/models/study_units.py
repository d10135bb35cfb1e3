"""``lightlab study``, stage 2: the units -- one (variant, seed) each: train (checkpoint + done
marker; a killed study resumes), refine and predict, in this process, in worker processes with
per-unit logs and a status line, or as Ray tasks; whether a unit's files are current."""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing as mp
import os
import re
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import replace
from pathlib import Path

import numpy as np

from lightlab.errors import LightlabError
from lightlab.io.atomic import atomic_write_bytes, atomic_write_json, file_sha256, read_json
from lightlab.io.interrupt import children_ignore_sigint, ignore_sigint
from lightlab.models.icp import ICP_FLIP_MARGIN
from lightlab.models.study_spec import DATASET_NAME
from lightlab.models.train import predict, read_checkpoint, refine_checkpoint, save_checkpoint, train
from lightlab.pipeline.cluster import ray_calls
from lightlab.pipeline.progress import format_duration


def _scored_unit(name: str, udir: Path, res_dir: Path, level_splits) -> tuple[dict, list[str]]:
    """``--score-only``: a unit's record and results files, which must all be there."""
    need = [udir / "done.json"] + [p for sp, lv in level_splits
                                   for p in (res_dir / f"{name}_{DATASET_NAME}-test-{lv}.csv",
                                             res_dir / f"{name}_{DATASET_NAME}-test-{lv}.csv.gates.json")]
    missing = [str(p) for p in need if not p.is_file()]
    if missing:
        raise LightlabError("--score-only: a unit's files are missing", file=missing[0],
                            expected="done.json and every level's results CSV with its .gates.json",
                            found=f"{len(missing)} missing, e.g. {missing[0]}")
    return read_json(udir / "done.json"), [str(p) for p in need[1::2]]


#: seconds between the status lines of a parallel study
STATUS_S = 30.0


_STEP_RE = re.compile(r"step (\d+)/(\d+)")


_START_RE = re.compile(r"^=== unit started at epoch ([0-9.]+)")


def _run_units_parallel(todo: list, workers: int, log_dir: Path, log) -> None:
    """Train and predict ``todo`` units in ``workers`` processes. Each unit's output goes to
    ``log_dir/<unit>.log``; the study prints one status line at most every :data:`STATUS_S`
    seconds (units done / running / waiting, elapsed, ETA) and a line per finished unit. A
    failed unit stops the study with its name and log file; finished units are kept (resume)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log(f"training {len(todo)} units with {workers} worker processes; each unit's output: {log_dir}/<unit>.log")
    t0 = time.perf_counter()
    finished: dict[str, float] = {}  # unit -> seconds from its first log line to done
    family = {item[0]: item[1].family for item in todo}
    with children_ignore_sigint() as started:  # Ctrl-C: reported once, by this process, never by a worker
        ex = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=ignore_sigint)
        try:
            # 3.11 starts the worker processes as tasks are submitted: inside the block
            futures = {ex.submit(_train_unit_logged, (*item, str(log_dir / f"{item[0]}.log"))): item[0]
                       for item in todo}
            started()
            _wait_for_units(ex, futures, finished, family, todo, log_dir, workers, t0, log)
        except KeyboardInterrupt:
            # stop the running units now instead of waiting for them to finish (a rerun redoes them);
            # ProcessPoolExecutor has no terminate() before Python 3.14
            for proc in list((getattr(ex, "_processes", None) or {}).values()):
                proc.terminate()
            ex.shutdown(wait=True, cancel_futures=True)
            raise
        except BaseException:  # a failed unit: the running ones finish and are kept (resume)
            ex.shutdown(wait=True, cancel_futures=True)
            raise
        ex.shutdown(wait=True)


def _wait_for_units(ex, futures: dict, finished: dict, family: dict, todo: list, log_dir: Path, workers: int,
                    t0: float, log) -> None:
    """Collect the units of ``futures`` as they finish, logging each and a status line."""
    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=STATUS_S, return_when=FIRST_COMPLETED)
        for fut in done:
            name = futures[fut]
            try:
                finished[name] = fut.result()
            except Exception as e:
                for other in pending:
                    other.cancel()
                raise LightlabError("a study unit failed", file=str(log_dir / f"{name}.log"), where=name,
                                    expected="the unit to train and predict",
                                    found=f"{type(e).__name__}: {str(e).strip()[:300]}") from e
            log(f"[{name}] done in {format_duration(finished[name])}")
        log(_status_line(todo, finished, family, log_dir, workers, time.perf_counter() - t0))


def _status_line(todo: list, finished: dict[str, float], family: dict[str, str], log_dir: Path, workers: int,
                 elapsed_s: float, started: set[str] | None = None, failed: set[str] | None = None) -> str:
    """``units 7/30 done, 2 running, 21 waiting, elapsed 12:03, ETA ~41:00 | unit: last line``.
    ETA: each waiting unit costs the mean time of its family's finished units (else the
    running ones' step rate, else the other families' mean), spread over the workers.
    A unit runs when its log exists, or (``started`` given: Ray) when it is in ``started``;
    ``failed`` (Ray) adds ``, N failed`` after the waiting count, and those units cost nothing."""
    now = time.time()
    running, waiting, remaining = [], [], 0.0
    mean = {f: float(np.mean([t for n, t in finished.items() if family[n] == f]))
            for f in set(family.values()) if any(family[n] == f for n in finished)}
    for name, *_ in todo:
        if name in finished or (failed and name in failed):
            continue
        path = log_dir / f"{name}.log"
        if (name in started) if started is not None else path.is_file():
            text = path.read_text(errors="replace").strip().splitlines() if path.is_file() else []
            last = text[-1] if text else ""
            starts = [float(m.group(1)) for ln in text if (m := _START_RE.match(ln))]
            spent = max(0.0, now - starts[-1]) if starts else 0.0
            m = _STEP_RE.search(last)
            guess = mean.get(family[name]) or (spent * int(m.group(2)) / max(1, int(m.group(1))) if m else None)
            remaining += max(0.0, (guess or spent) - spent)
            running.append(f"{name}: {last.split(' ', 1)[-1][:70]}")
        else:
            waiting.append(name)
    fallback = float(np.mean(list(mean.values()))) if mean else None
    rough = any(family[n] not in mean for n in waiting)
    if waiting and fallback is None:
        eta = "?"
    else:
        remaining += sum(mean.get(family[n], fallback) for n in waiting)
        eta = ("~" if rough else "") + format_duration(remaining / max(1, workers))
    return (f"units {len(finished)}/{len(todo)} done, {len(running)} running, {len(waiting)} waiting, "
            + (f"{len(failed)} failed, " if failed is not None else "")
            + f"elapsed {format_duration(elapsed_s)}, ETA {eta}" + "".join(f" | {r}" for r in running))


def unit_resources(cfg) -> dict:
    """The Ray resource request of one study unit (a TrainConfig): ``num_cpus`` = its torch
    threads, ``num_gpus`` = 1 when it runs on CUDA (``device`` ``cuda`` or ``cuda:N``), else 0."""
    return {"num_cpus": int(cfg.threads), "num_gpus": 1 if str(cfg.device).split(":")[0] == "cuda" else 0}


def _run_units_ray(todo: list, session, out: Path, log) -> None:
    """Train and predict ``todo`` units as Ray tasks (``study --ray``): one task per unit
    (:func:`_train_unit_logged`, its output in ``logs/<unit>.log`` on the shared folder)
    reserving :func:`unit_resources`; a worker that dies is retried by Ray, lightlab's own
    errors are not. Status lines as :func:`_run_units_parallel`'s, plus the failed count; a
    failed unit is printed at once with its node and error, and the study stops (LightlabError)
    once the others finished. Every path a task gets is absolute (workers have their own cwd)."""
    run_calls, Call = ray_calls()
    out = out.resolve()
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    calls = []
    for name, cfg, udir, predictions in todo:
        cfg = replace(cfg, dataset=str(Path(cfg.dataset).resolve()))
        predictions = [(str(Path(d).resolve()), str(Path(r).resolve()), sl, icp) for d, r, sl, icp in predictions]
        item = (name, cfg, str(Path(udir).resolve()), predictions, str(log_dir / f"{name}.log"))
        calls.append(Call(name, _train_unit_logged, (item,), unit_resources(cfg),
                          needs=[str(out / "units"), cfg.dataset] + sorted({d for d, *_ in predictions} - {cfg.dataset})))
    log(f"training {len(todo)} units as Ray tasks ({_resources_text(calls[0].resources)} each); each unit's "
        f"output: {log_dir}/<unit>.log")
    t0 = time.perf_counter()
    finished: dict[str, float] = {}
    family = {item[0]: item[1].family for item in todo}
    last = {"t": time.perf_counter(), "line": ""}

    def on_result(call, seconds: float) -> None:
        finished[call.name] = seconds
        log(f"[{call.name}] done in {format_duration(seconds)}")
        last["t"] = 0.0  # a status line after every finished unit

    def status(st) -> None:
        if time.perf_counter() - last["t"] < STATUS_S:
            return
        last["t"] = time.perf_counter()
        log(_status_line(todo, finished, family, log_dir, st.parallel, time.perf_counter() - t0,
                         started=set(st.running), failed=set(st.failed)))

    run_calls(session, out, calls, on_result=on_result, status=status, message=log, what="study units")


def _resources_text(res: dict) -> str:
    return f"{res['num_cpus']} CPU" + (f", {res['num_gpus']} GPU" if res.get("num_gpus") else "")


def _train_unit_logged(item) -> float:
    """:func:`_train_unit` in a worker process, its output (and stray prints) in the unit's log
    file; returns the unit's seconds."""
    *unit, log_path = item
    t0 = time.perf_counter()
    with open(log_path, "a", encoding="utf-8", buffering=1) as fh, \
            contextlib.redirect_stdout(fh), contextlib.redirect_stderr(fh):
        # a resumed unit appends to its log; the status line times it from its last start
        fh.write(f"=== unit started at epoch {time.time():.1f} ({time.strftime('%Y-%m-%d %H:%M:%S')})\n")
        _train_unit(tuple(unit), lambda m: fh.write(f"{time.strftime('%H:%M:%S')} {m}\n"))
    return time.perf_counter() - t0


# TrainConfig fields that do not change a unit's model: where the data lie, how many threads or
# which device ran it, and the refiner (compared on its own, as it can be added to a finished unit)
_NOT_MODEL_SETTINGS = ("dataset", "threads", "device", "refiner_steps", "refine_iters")


def _unit_settings(cfg) -> dict:
    """The settings of a unit's TrainConfig that shape its model (JSON-able)."""
    return {k: v for k, v in dataclasses.asdict(cfg).items() if k not in _NOT_MODEL_SETTINGS}


def _changed_settings(recorded: dict, cfg) -> list[tuple[str, object, object]]:
    """``(field, recorded, wanted)`` for every model setting that differs; a field the record
    lacks (added later) counts as its default."""
    want = _unit_settings(cfg)
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    return [(k, recorded.get(k, defaults.get(k)), w) for k, w in want.items() if recorded.get(k, defaults.get(k)) != w]


def _refiner_state(steps, iters) -> tuple:
    """(refiner steps, test iterations) as compared on resume; (0, None) without a refiner
    (records written before the refiner existed have neither key)."""
    steps = int(steps or 0)
    return (steps, int(iters if iters is not None else 3) if steps else None)


def _train_unit(item, log=None) -> str:
    """Bring one unit to its recipe state, then predict every test level.

    Stages, each resumable: (1) the detector/selector (or PVN-Lite) -> ``model.pt`` +
    ``done.json`` (the done marker, written last); (2) RGB only, when the recipe's
    ``refiner_steps`` differs from the unit's: Refiner-Lite trained on the frozen model
    (``base.pt`` keeps the unrefined checkpoint, so the refiner can be retrained or removed);
    (3) predictions on every (dataset, results folder, levels, ICP iterations) of the item, each
    redone when its checkpoint hash is not ``model.pt``'s or it was made with other ICP settings."""
    name, cfg, udir, predictions = item
    udir = Path(udir)
    # worker processes print (their stdout is the parent's), so a parallel study shows progress too
    log = log or (lambda m: print(m, flush=True))

    def progress_for(what: str, total: int, offset: int = 0):
        every, t0 = max(1, total // 10), time.perf_counter()

        def progress(step: int, loss: float) -> None:
            k = step - offset + 1
            if k % every == 0:
                el = time.perf_counter() - t0
                log(f"[{name}] {what} step {k}/{total} loss {loss:.4f}  {el:.0f} s (eta {el / k * (total - k):.0f} s)")
        return progress

    if not ((udir / "done.json").is_file() and (udir / "model.pt").is_file()):
        log(f"[{name}] training {cfg.steps} steps x {cfg.batch}")
        ck = train(replace(cfg, refiner_steps=0), progress=progress_for("training", cfg.steps))
        save_checkpoint(_portable(ck, udir), udir / "model.pt")
        rec = {"train_time_s": ck["train_time_s"], "loss_first": ck["losses"][0], "loss_last": ck["losses"][-1],
               "loss_first10": float(np.mean(ck["losses"][:10])), "loss_last10": float(np.mean(ck["losses"][-10:])),
               "versions": ck["versions"], "steps": cfg.steps, "refiner_steps": 0,
               "config": _unit_settings(cfg)}
        atomic_write_json(udir / "done.json", rec, pretty=True)
    rec = read_json(udir / "done.json")
    if _refiner_state(rec.get("refiner_steps"), rec.get("refine_iters")) != _refiner_state(cfg.refiner_steps,
                                                                                          cfg.refine_iters):
        base = udir / "base.pt"
        if not base.is_file():  # model.pt is still the unrefined checkpoint
            atomic_write_bytes(base, (udir / "model.pt").read_bytes())
        base_ck = read_checkpoint(base)
        rec.update({"refiner_steps": cfg.refiner_steps, "refine_iters": cfg.refine_iters, "refiner_train_time_s": 0.0,
                    "refiner_loss_first10": None, "refiner_loss_last10": None})
        if cfg.refiner_steps > 0:
            log(f"[{name}] refiner {cfg.refiner_steps} steps x {cfg.batch} on the frozen model")
            n0 = len(base_ck["losses"])
            ck = refine_checkpoint(base_ck, cfg.refiner_steps, cfg.refine_iters, cfg.threads,
                                   progress=progress_for("refiner", cfg.refiner_steps, n0), dataset=cfg.dataset)
            save_checkpoint(_portable(ck, udir), udir / "model.pt")
            rec.update({"refiner_train_time_s": ck["refiner_train_time_s"],
                        "refiner_loss_first10": float(np.mean(ck["losses"][n0:n0 + 10])),
                        "refiner_loss_last10": float(np.mean(ck["losses"][-10:]))})
        else:  # the unrefined checkpoint, byte for byte
            atomic_write_bytes(udir / "model.pt", base.read_bytes())
        atomic_write_json(udir / "done.json", rec, pretty=True)
    for ds_dir, res_dir, split_levels, icp in predictions:
        _predict_unit(name, udir, ds_dir, res_dir, split_levels, cfg.threads, log, icp)
    return name


def _portable(ck: dict, udir: Path) -> dict:
    """The checkpoint with its training dataset recorded relative to the unit folder, so the
    bytes do not depend on the working directory or where the study folder lies (the study
    always passes the dataset explicitly when it uses a checkpoint)."""
    return {**ck, "config": {**ck["config"], "dataset": os.path.relpath(Path(ck["config"]["dataset"]).resolve(),
                                                                         Path(udir).resolve())}}


def _prediction_current(csv: Path, model: Path, sha: str, icp: tuple) -> bool:
    """Whether ``csv`` (and its ``.gates.json``) was predicted by this checkpoint with these ICP
    settings (a prediction from another checkpoint, e.g. before the refiner, is redone)."""
    side = Path(str(csv) + ".gates.json")
    if not (csv.is_file() and side.is_file()):
        return False
    rec = read_json(side)
    made_by = rec.get("checkpoint_sha256")
    same_model = made_by == sha if made_by else csv.stat().st_mtime >= model.stat().st_mtime
    return same_model and _icp_recorded(rec) == icp_key(icp)


def icp_key(icp: tuple) -> tuple:
    """(iterations, flips, flip margin) as a prediction records them: no flips without ICP, no
    margin without flips; ``icp`` is (iterations, flips) or (iterations, flips, margin)."""
    iters = int(icp[0])
    flips = bool(icp[1]) and iters > 0
    margin = float(icp[2]) if len(icp) > 2 and flips else ICP_FLIP_MARGIN
    return iters, flips, (round(margin, 9) if flips else None)


def _icp_recorded(rec: dict) -> tuple:
    return icp_key((rec.get("icp_iters", 0), rec.get("icp_flips", False),
                    rec.get("icp_flip_margin", ICP_FLIP_MARGIN)))


def _results_csv(res_dir, name: str, level: str, base: str = "test") -> Path:
    """BOP19 results file of ``name`` at ``level`` of split ``base`` (``test``, or the
    validation split's name)."""
    return Path(res_dir) / f"{name}_{DATASET_NAME}-{base}-{level}.csv"


def _stale_predictions(name: str, udir: Path, predictions: list) -> int:
    """How many of a unit's result files are missing or out of date."""
    model = Path(udir) / "model.pt"
    sha = file_sha256(model)
    return sum(not _prediction_current(_results_csv(r, name, lv, sp.split("_", 1)[0]), model, sha, icp)
               for _, r, split_levels, icp in predictions for sp, lv in split_levels)


def _predict_unit(name, udir, ds_dir, res_dir, split_levels, threads, log=None, icp: tuple = (0, False, None)) -> list[str]:
    """Predict ``split_levels`` [(split, level)] of ``ds_dir`` with the unit's ``model.pt`` into
    ``res_dir`` (files that are current are kept), with ``icp`` = (ICP iterations, flips[, flip
    margin]); a split other than ``test_*`` (validation) is named by its own base in the file name;
    returns the CSV paths in level order."""
    model = Path(udir) / "model.pt"
    sha = file_sha256(model)
    files = []
    for sp, lv in split_levels:
        csv = _results_csv(res_dir, name, lv, sp.split("_", 1)[0])
        if not _prediction_current(csv, model, sha, icp):
            csv.parent.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            iters, flips, margin = icp_key(icp)
            summ = predict(model, ds_dir, sp, csv, threads=threads, icp_iters=iters, icp_flips=flips,
                           icp_flip_margin=margin if margin is not None else ICP_FLIP_MARGIN)
            if log:
                log(f"[{name}] predicted {sp} of {Path(ds_dir).name}"
                    + (f" with {icp[0]} ICP iterations" + (" and flips" if icp[1] else "") if icp[0] else "")
                    + f": {summ['n_estimates']} estimates in {time.perf_counter() - t0:.0f} s")
        files.append(str(csv))
    return files
