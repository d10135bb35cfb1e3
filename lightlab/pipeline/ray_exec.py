"""Render a plan's units as Ray tasks, on a local Ray instance or a cluster (``render --ray``).

Only ``lightlab render --ray`` imports this module (and so Ray, the optional extra
``lightlab[ray]``). The executor plugs into :func:`lightlab.pipeline.run.render_plan`, so the
folder, its locks, per-unit and per-view markers, resume and finalisation are those of a
local run, and so are the bytes: a unit's output depends only on (recipe, seed, unit id),
never on the node, the order or the number of retries.

- Each unit is one task that plans its own scene from the shipped plan (unit keys, recipe,
  models; see :class:`lightlab.plan.build.LazyScenes`) and renders it; it reserves
  ``num_cpus`` = its Dr.Jit render threads. A task whose worker process or node dies is
  retried up to ``MAX_RETRIES`` times (it resumes after its finished views); an error raised
  by lightlab itself is not retried (it would fail again) and is reported with its unit and node.
- The output folder must be one folder that every node sees (NFS, a cluster file system):
  before any unit runs, a probe task on every node reads a file the driver wrote and writes
  one back that the driver reads (:func:`check_shared_folder`).
- While a task runs it leaves ``.lightlab/ray/<split>_<scene>.json`` (node, host, pid), so a
  unit whose worker died is reported with the node it died on.
"""

from __future__ import annotations

import os
import platform
import secrets
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from lightlab import __version__
from lightlab import types as T
from lightlab.bop import layout
from lightlab.errors import LightlabError
from lightlab.io.atomic import atomic_write_json, atomic_write_text, read_json
from lightlab.pipeline.progress import ProgressReporter
from lightlab.pipeline.run import _marker, render_unit_once
from lightlab.pipeline.unit import STATE_DIR
from lightlab.rendering.backend import set_thread_count, set_variant

MAX_RETRIES = 3  # re-runs of a unit whose worker process or node died (not of lightlab's own errors)
PROBE_TIMEOUT_S = 120.0  # every node must answer the shared-folder probe within this
POLL_S = 0.5  # how long the driver waits for a finished task before it refreshes the progress
# drjit 1.5: with a single Dr.Jit thread mi.Bitmap's EXR loader deadlocks (see run._render_units),
# so a unit that reserves one CPU still runs two threads
MIN_RENDER_THREADS = 2


def _running_record(root: Path, unit: T.UnitKey) -> Path:
    return root / STATE_DIR / "ray" / f"{unit.split}_{layout.scene_dir_name(unit.scene_id)}.json"


def _node_facts() -> dict:
    ctx = ray.get_runtime_context()
    return {"node_id": ctx.get_node_id(), "host": platform.node(), "ip": ray.util.get_node_ip_address(),
            "pid": os.getpid()}


def _unit_task(plan: T.DatasetPlan, unit: T.UnitKey, root: str, variant: str, threads: int, wait: bool) -> dict:
    """One unit on a Ray worker: ``{"result": ..., "node": ...}``, ``{"deferred": True}`` when
    another run holds it, or ``{"error": text, "node": ...}`` for an error of lightlab's own."""
    node = _node_facts()
    out = Path(root)
    if not (out / STATE_DIR / "state.json").is_file():
        # never create the folder here: a node that does not share it would render into its own disk
        return {"error": f"the output folder {root} is not visible on this node (no {STATE_DIR}/state.json)",
                "node": node}
    record = _running_record(out, unit)
    atomic_write_json(record, {"unit": unit.unit_id, **node, "started_unix": round(time.time(), 3)})
    set_variant(variant)
    set_thread_count(max(MIN_RENDER_THREADS, threads))
    try:
        res = render_unit_once(plan, unit, out, variant, on_image=None, wait=wait)
    except LightlabError as exc:
        return {"error": exc.format(), "node": node}
    except OSError as exc:  # disk full, permissions, a file in the way: the user can fix these
        return {"error": f"{exc.strerror or exc} ({exc.filename})", "node": node}
    except Exception as exc:  # noqa: BLE001 - reported with its unit and node, not retried
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return {"error": f"{tb} (a bug: please report it with this unit)", "node": node}
    record.unlink(missing_ok=True)
    return {"result": res, "node": node} if res is not None else {"deferred": True, "node": node}


def _probe_task(root: str, token: str) -> dict:
    """On one node: read the driver's probe file, write this node's answer beside it."""
    facts = _node_facts()
    facts.update(lightlab=__version__)
    probe = Path(root) / STATE_DIR / "probe" / f"{token}.txt"
    try:
        seen = probe.read_text() == token
    except OSError:
        seen = False
    facts["seen"] = seen
    if seen:
        atomic_write_text(probe.with_name(f"{token}.{facts['node_id']}.txt"), facts["node_id"])
    return facts


_UNIT = ray.remote(max_retries=MAX_RETRIES)(_unit_task)
_PROBE = ray.remote(num_cpus=0, max_retries=0)(_probe_task)


def probe_problems(root: Path, token: str, answers: list[dict]) -> list[str]:
    """What is wrong with each node's probe answer (empty: every node shares ``root`` and runs
    this lightlab). A node must have read the driver's file and written one the driver reads."""
    problems = []
    for a in answers:
        who = f"node {a.get('ip')} ({a.get('host')})"
        reply = root / STATE_DIR / "probe" / f"{token}.{a.get('node_id')}.txt"
        if not a.get("seen"):
            problems.append(f"{who} cannot read {root / STATE_DIR / 'probe'} (the folder is not on storage it mounts "
                            "at the same path)")
        elif not (reply.is_file() and reply.read_text() == a.get("node_id")):
            problems.append(f"{who} wrote its answer where this machine does not see it")
        elif a.get("lightlab") != __version__:
            problems.append(f"{who} runs lightlab {a.get('lightlab')}, this driver {__version__} (the bytes "
                            "would differ)")
    return problems


def check_shared_folder(root: Path) -> None:
    """Refuse to render unless every alive Ray node with CPUs reads a file the driver wrote in
    ``root`` and writes one the driver reads (LightlabError, exit code 2, naming the nodes)."""
    token = secrets.token_hex(8)
    probe_dir = root / STATE_DIR / "probe"
    atomic_write_text(probe_dir / f"{token}.txt", token)
    nodes = [n for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) > 0]
    try:
        refs = [_PROBE.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False))
                .remote(str(root), token) for n in nodes]
        ready, late = ray.wait(refs, num_returns=len(refs), timeout=PROBE_TIMEOUT_S)
        answers = ray.get(ready)
        problems = probe_problems(root, token, answers)
        if late:
            problems.append(f"{len(late)} node(s) did not answer the folder probe within {PROBE_TIMEOUT_S:g} s")
    finally:
        for p in probe_dir.glob(f"{token}*"):
            p.unlink(missing_ok=True)
    if problems:
        raise LightlabError(f"the output folder is not shared with every Ray node: {'; '.join(problems)}",
                            file=str(root), expected="--out on storage that every node mounts at the same path "
                                                     "(NFS, a cluster file system), and one lightlab version")


@dataclass
class RayExecutor:
    """Renders units as Ray tasks (see the module docstring). ``address``: a running
    cluster's (``HOST:PORT``, or ``auto``); None starts a local Ray instance for this run."""

    address: str | None = None
    cpus_per_unit: int = 2  # num_cpus of each unit task = its Dr.Jit render threads (>= 2 run)
    started: bool = False

    def connect(self) -> None:
        """Join the cluster (or start a local instance) unless already connected."""
        if ray.is_initialized():
            return
        kwargs = dict(include_dashboard=False, logging_level="WARNING")
        if self.address is None:
            # a fresh instance of this machine only, never a cluster that happens to run here
            try:
                ray.init(address="local", num_cpus=os.cpu_count() or 1, object_store_memory=256 * 2**20, **kwargs)
            except Exception as exc:  # noqa: BLE001 - Ray raises a bare Exception when its daemons time out
                raise LightlabError(f"could not start a local Ray instance: {str(exc).splitlines()[0][:300]}",
                                    expected="run the same command again (on a loaded machine Ray's daemons can "
                                             "time out while starting), or --ray HOST:PORT of a running "
                                             "cluster") from None
        else:
            try:
                ray.init(address=self.address, **kwargs)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise LightlabError(f"cannot join the Ray cluster at {self.address}: {exc}",
                                    expected="the address `ray start --head` printed (HOST:PORT), on a "
                                             "running cluster", found=self.address) from None
        self.started = True
        biggest = max((n.get("Resources", {}).get("CPU", 0) for n in ray.nodes() if n.get("Alive")), default=0)
        if self.cpus_per_unit > biggest:
            self.shutdown()
            raise LightlabError(f"--ray-cpus {self.cpus_per_unit}: no Ray node has that many CPUs "
                                f"(the largest has {biggest:g})", expected=f"--ray-cpus <= {biggest:g}",
                                found=str(self.cpus_per_unit))

    def shutdown(self) -> None:
        if self.started and ray.is_initialized():
            ray.shutdown()
        self.started = False

    def check_root(self, root: Path) -> None:
        self.connect()
        check_shared_folder(root.resolve())

    def _slots(self) -> int:
        """Units in flight: twice what the cluster runs at once, so no node waits for the driver."""
        cpus = ray.cluster_resources().get("CPU", 1)
        return max(1, 2 * int(cpus // self.cpus_per_unit))

    def __call__(self, plan: T.DatasetPlan, root: Path, variant: str, units: list, reporter: ProgressReporter,
                 results: list, wait: bool) -> list:
        """Render ``units``; returns those another run held. Raises LightlabError (after every
        other unit finished) when some units failed, naming each with its node and error."""
        self.connect()
        root = root.resolve()
        plan_ref = ray.put(plan)
        images_per_view = (len(plan.lighting.levels) if plan.lighting else 1) * len(plan.camera_conditions())
        queue = list(reversed(units))
        in_flight: dict = {}
        deferred, failed, done = [], [], 0
        while queue or in_flight:
            slots = self._slots()
            while queue and len(in_flight) < slots:
                unit = queue.pop()
                ref = _UNIT.options(num_cpus=self.cpus_per_unit).remote(plan_ref, unit, str(root), variant,
                                                                       self.cpus_per_unit, wait)
                in_flight[ref] = unit
            reporter.set_units(done, len(in_flight), len(failed))
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=POLL_S)
            for ref in ready:
                unit = in_flight.pop(ref)
                try:
                    out = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker or node died MAX_RETRIES + 1 times
                    out = {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}",
                           "node": self._last_node(root, unit)}
                if "error" in out:
                    failed.append((unit, out))
                    node = out.get("node") or {}
                    reporter.message(f"lightlab: {unit.unit_id} failed on node {node.get('ip')} "
                                     f"({node.get('host')}): {out['error']}")
                elif out.get("deferred"):
                    if not _marker(root, unit).exists():
                        deferred.append(unit)
                else:
                    results.append(out["result"])
                    done += 1
                    reporter.set_units(done, len(in_flight), len(failed))  # before the line advance may print
                    reporter.advance(unit.n_views * images_per_view)
            reporter.set_units(done, len(in_flight), len(failed))
        if failed:
            unit, out = failed[0]
            node = out.get("node") or {}
            raise LightlabError(f"{len(failed)} of {len(units)} units failed on Ray, e.g. {unit.unit_id} on node "
                                f"{node.get('ip')} ({node.get('host')}): {out['error']}",
                                file=str(root), expected="fix the cause and run the same command again: finished "
                                                         "units are kept")
        return deferred

    @staticmethod
    def _last_node(root: Path, unit: T.UnitKey) -> dict | None:
        """The node a dead task last ran on, from its running record (None when it left none)."""
        try:
            return read_json(_running_record(root, unit))
        except (OSError, ValueError):
            return None
