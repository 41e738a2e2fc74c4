"""A :class:`HierarchicalCollector` in a second process, collecting ahead of the learner.

HAC's loop alternates: collect an episode, then learn from it. On a machine with a second
core the next episode can be collected while this one's updates run, acting with the actors
from before those updates (a one-episode policy lag, ``--collect ahead``): the learner sends
the actors' numpy copies, the process runs one training episode with them and sends the
batch back. Fork start method (Linux, macOS): the process starts as a copy of the collector,
its env and its RNGs, and never touches torch's networks or devices.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import signal
import traceback

from tensordict import TensorDictBase

from hacx_torchrl.collector import HierarchicalCollector
from hacx_torchrl.hierarchy import Hierarchy

__all__ = ["CollectorProcess"]


class CollectorProcess:
    """Runs training episodes of a copy of ``collector`` in its own process, one request at a time.

    :meth:`request` sends the hierarchy's current actors and starts one
    :meth:`HierarchicalCollector.rollout` with them; :meth:`result` waits for its batch.
    Between the two the caller's process is free (e.g. for the learning step). The copy's
    RNGs continue from the collector's state when the process starts; ``collector`` itself
    is not used by the process (keep it for evaluation). Use as a context manager or call
    :meth:`close`.

    Examples:
        >>> import hacx_envs
        >>> from hacx_torchrl import GoalEnv, Hierarchy, HierarchicalCollector, preset
        >>> from hacx_torchrl.collector_process import CollectorProcess
        >>> env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
        >>> agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
        >>> collector = HierarchicalCollector(env, agent, frames_per_batch=1)
        >>> with CollectorProcess(collector) as proc:
        ...     proc.request(agent)  # the next episode acts with these actors ...
        ...     batch = proc.result()  # ... while this process does something else
        >>> int(batch["episodes"].numel())
        1
    """

    def __init__(self, collector: HierarchicalCollector) -> None:
        if not isinstance(collector, HierarchicalCollector):
            raise TypeError(f"CollectorProcess: needs a HierarchicalCollector, got {type(collector).__name__}")
        ctx = mp.get_context("fork")  # the copy inherits the env; nothing is pickled to start it
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(collector, child, self._conn), daemon=True, name="hacx-collector")
        self._proc.start()
        child.close()
        self._pending = False

    def request(self, agent: Hierarchy) -> None:
        """Start the next training episode, acting with ``agent``'s actors as they are now."""
        if self._pending:
            raise RuntimeError("CollectorProcess.request: the previous episode's result() was not read")
        self._conn.send_bytes(pickle.dumps(agent.numpy_actors(), protocol=pickle.HIGHEST_PROTOCOL))
        self._pending = True

    def result(self) -> TensorDictBase:
        """The requested episode's batch (as :meth:`HierarchicalCollector.rollout` returns it)."""
        if not self._pending:
            raise RuntimeError("CollectorProcess.result: no episode was requested")
        try:
            status, payload = pickle.loads(self._conn.recv_bytes())
        except EOFError:
            raise RuntimeError(f"CollectorProcess: the collector process died (exit code {self._proc.exitcode})") from None
        self._pending = False
        if status != "ok":
            raise RuntimeError(f"CollectorProcess: the collector process failed:\n{payload}")
        return payload

    def close(self) -> None:
        """Stop the process (an episode still running is discarded)."""
        if self._proc.is_alive():
            stop_process(self._proc, self._proc.terminate if self._pending else lambda: self._conn.send_bytes(b""))
        self._conn.close()
        self._pending = False

    def __enter__(self) -> CollectorProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def stop_process(proc, ask) -> None:
    """Stop a helper process: ``ask()`` it to (it terminates it where the pipe is gone), kill it after 10 s."""
    try:
        ask()
    except OSError:
        proc.terminate()
    proc.join(timeout=10)
    if proc.is_alive():
        proc.kill()
        proc.join()


def _serve(collector: HierarchicalCollector, conn, learner_end) -> None:
    # The fork copied the learner's end of the pipe: close it here, or a learner killed by a
    # signal leaves that copy open, recv() never sees EOF and this process waits forever.
    learner_end.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the learner's to handle; it closes us
    import torch

    torch.set_num_threads(1)
    while True:
        try:
            message = conn.recv_bytes()
        except (EOFError, OSError):
            return  # the learner is gone
        if not message:
            return
        try:
            collector.set_actors(pickle.loads(message))
            reply = ("ok", collector.rollout())
        except Exception:  # the learner raises it with this traceback
            reply = ("error", traceback.format_exc())
        try:
            conn.send_bytes(pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL))
        except (BrokenPipeError, OSError):
            return  # the learner is gone (e.g. killed mid-episode)
