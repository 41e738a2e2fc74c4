"""Levels' updates in a second process, on networks and optimizer state in shared memory.

A learning step's levels are independent (own networks, optimizers and batches), but two
threads of this project's updates share one interpreter: every tensor op takes the GIL for
its dispatch, and a level's update is ~270 ops of which only 38 are GEMMs, so two threads
gain little (docs/benchmarks.md). A forked process has its own interpreter. The networks'
parameters and :class:`~hacx_torchrl.flat_adam.FlatAdam`'s buffers are moved into shared
memory before the fork, so an update made there is the update made here, and the caller's
checkpoints, evaluations and actor copies see it. Each job's rows (already drawn and gathered
by the caller, so the sampling stream does not change) are copied into a shared staging
buffer. Both processes take the jobs, from opposite ends of the list, and each job runs
exactly once. Fork start method (Linux, macOS).
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import traceback
from collections.abc import Callable, Iterable

import torch
import torch.multiprocessing  # noqa: F401  (registers the reductions that send shared tensors by handle)
from tensordict import TensorDict, TensorDictBase

from hacx_torchrl.collector_process import stop_process
from hacx_torchrl.flat_adam import FlatAdam

__all__ = ["LearnerProcess"]

_FREE, _HERE, _THERE = 0, 1, 2  # who claimed a job


class LearnerProcess:
    """Runs some of a learning step's jobs in a forked process, the rest in the caller's.

    ``run(name, rows, extra)`` is one job: a learner's updates on its gathered ``rows``
    (and rows ``extra`` for an extra actor term, or ``None``), returning its metrics. It runs in
    both processes against the same memory, so everything a job changes must be in
    ``share``: modules (their parameters and buffers) and :class:`FlatAdam` optimizers,
    which are moved into shared memory here, in place, before the fork.

    One learning step: :meth:`begin`, :meth:`submit` each job that may run there (it stages
    the rows and the process starts on it at once), then for each job in order
    :meth:`claim` it here and, if that succeeds, run it on :meth:`staged` rows; :meth:`finish`
    returns the metrics of the jobs the process ran. :meth:`valid` is ``False`` once the shared
    state was replaced (e.g. an optimizer's ``load_state_dict``): then close it and make a new one.

    Examples:
        >>> net = torch.nn.Linear(2, 1)
        >>> def run(name, rows, extra):
        ...     with torch.no_grad():
        ...         net.bias.add_(rows.get("x").sum())
        ...     return {name: net.bias.item()}
        >>> _ = torch.nn.init.zeros_(net.bias)
        >>> with LearnerProcess(run, share=[net]) as proc:
        ...     proc.begin(1)
        ...     proc.submit(0, "a", TensorDict({"x": torch.ones(3)}, [3]))
        ...     if proc.claim(0):  # taken here, unless the process claimed it first
        ...         _ = run("a", *proc.staged(0))
        ...     _ = proc.finish()
        >>> net.bias.item()  # once, wherever it ran
        3.0
    """

    def __init__(self, run: Callable[[str, TensorDictBase, TensorDictBase | None], dict],
                 *, share: Iterable[torch.nn.Module | FlatAdam], max_jobs: int = 64) -> None:
        self._shared = []  # (tensor, its data_ptr) and (FlatAdam, its buffers) checked by valid()
        for obj in share:
            if isinstance(obj, FlatAdam):
                self._shared.append((obj, obj.share_memory_()))
            elif isinstance(obj, torch.nn.Module):
                obj.share_memory()
                self._shared += [(t, t.data_ptr()) for t in (*obj.parameters(), *obj.buffers())]
            else:
                raise TypeError(f"LearnerProcess: share takes modules and FlatAdam optimizers, got {type(obj).__name__}")
        if any(t.device.type != "cpu" for t, _ in self._shared if isinstance(t, torch.Tensor)):
            raise ValueError("LearnerProcess: shared memory is CPU memory; the shared modules must be on the CPU")
        ctx = mp.get_context("fork")  # the copy inherits the learners; nothing is pickled to start it
        self._claims = ctx.Array("b", max_jobs)
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(run, self._shared, self._claims, child, self._conn),
                                 daemon=True, name="hacx-learner")
        self._proc.start()
        child.close()
        self._stage: dict[str, dict] = {}  # name -> {key: shared tensor}, grown as batches grow
        self._jobs: dict[int, tuple] = {}  # this step's submitted jobs: j -> (name, rows, extra rows)

    def valid(self) -> bool:
        """Is the shared state still the one the process sees (nothing replaced since the fork)?"""
        return self._proc.is_alive() and all(
            (obj._flat is ref) if isinstance(obj, FlatAdam) else obj.data_ptr() == ref for obj, ref in self._shared)

    def begin(self, jobs: int) -> None:
        """Start a learning step of ``jobs`` job indices (``0 .. jobs - 1``), all unclaimed."""
        if self._jobs:
            raise RuntimeError("LearnerProcess.begin: the previous step's finish() was not called")
        if jobs > len(self._claims):
            raise ValueError(f"LearnerProcess.begin: at most {len(self._claims)} jobs, got {jobs}")
        self._claims[:] = bytes(len(self._claims))  # the process is idle: every reply of the last step was read

    def submit(self, j: int, name: str, rows: TensorDictBase, extra: TensorDictBase | None = None) -> None:
        """Stage job ``j`` (``run(name, rows, extra)``) and let the process try to claim it."""
        sizes = [self._put(name, rows)] + ([self._put(name + "/extra", extra)] if extra is not None else [])
        self._jobs[j] = (name, *sizes)
        self._conn.send(("run", j, name, *sizes))

    def _put(self, name: str, td: TensorDictBase) -> int:
        n, keys = td.shape[0], td.keys(include_nested=True, leaves_only=True)
        stage = self._stage.get(name)
        if stage is None or set(stage) != set(keys) or any(
                stage[k].shape[0] < n or stage[k].shape[1:] != td.get(k).shape[1:] or stage[k].dtype != td.get(k).dtype
                for k in keys):
            stage = {k: torch.empty_like(td.get(k)).share_memory_() for k in keys}
            self._stage[name] = stage
            self._conn.send(("stage", name, stage))  # once per size: the process keeps the handles
        for k in keys:
            stage[k][:n].copy_(td.get(k))
        return n

    def staged(self, j: int) -> tuple[TensorDictBase, TensorDictBase | None]:
        """Job ``j``'s ``(rows, extra)`` as submitted (views of the staging buffers)."""
        name, *sizes = self._jobs[j]
        out = [_view(self._stage[n], size) for n, size in zip((name, name + "/extra"), sizes)]
        return out[0], (out[1] if len(out) > 1 else None)

    def claim(self, j: int) -> bool:
        """Take job ``j`` here; ``False`` if the process has it (unsubmitted jobs are always ours)."""
        return _claim(self._claims, j, _HERE)

    def finish(self) -> dict[int, dict]:
        """Wait for the process's replies to this step's jobs: ``{j: metrics}`` of those it ran."""
        out, pending, self._jobs = {}, len(self._jobs), {}
        while pending:
            try:
                status, j, payload = self._conn.recv()
            except EOFError:
                raise RuntimeError(f"LearnerProcess: the learner process died (exit code {self._proc.exitcode})") from None
            pending -= 1
            if status == "error":
                raise RuntimeError(f"LearnerProcess: job {j} failed in the learner process:\n{payload}")
            if status == "ok":
                out[j] = payload
        return out

    def close(self) -> None:
        """Stop the process; the shared state stays where it is (in shared memory)."""
        if self._proc.is_alive():
            stop_process(self._proc, lambda: self._conn.send(None))
        self._conn.close()
        self._jobs = {}

    def __enter__(self) -> LearnerProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _view(stage: dict, n: int) -> TensorDictBase:
    td = TensorDict({}, batch_size=[n])
    for k, t in stage.items():
        td.set(k, t[:n])
    return td


def _claim(claims, j: int, who: int) -> bool:
    with claims.get_lock():
        if claims[j] == _FREE:
            claims[j] = who
        return claims[j] == who


def _serve(run, shared, claims, conn, caller_end) -> None:
    caller_end.close()  # or a caller killed by a signal leaves a copy open and recv() never sees EOF
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the caller's to handle; it closes us
    torch.set_num_threads(1)
    stage: dict[str, dict] = {}
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return  # the caller is gone
        if message is None:
            return
        if message[0] == "stage":
            stage[message[1]] = message[2]
            continue
        _, j, name, *sizes = message
        if not _claim(claims, j, _THERE):
            reply = ("skipped", j, None)
        else:
            try:
                rows = [_view(stage[n], size) for n, size in zip((name, name + "/extra"), sizes)]
                reply = ("ok", j, run(name, rows[0], rows[1] if len(rows) > 1 else None))
                if not all(obj._flat is ref for obj, ref in shared if isinstance(obj, FlatAdam)):
                    raise RuntimeError("an optimizer's state left shared memory (its step fell back to Adam's own)")
            except Exception:  # the caller raises it with this traceback
                reply = ("error", j, traceback.format_exc())
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return
