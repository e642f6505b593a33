"""A training step compiled once by ``torch.compile``, called with few guard checks."""

from __future__ import annotations

import contextlib
import signal
import statistics
import threading
import types
import warnings
from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

import torch
from torch import Tensor
from torch.utils._pytree import TreeSpec, tree_leaves, tree_structure, tree_unflatten

from robotkit.agents.batch import Batch

S = TypeVar("S")
"""The state a step reads and writes: a NamedTuple (a pytree) of tensors."""
T = TypeVar("T")
"""What the step returns."""


class UpdateCompileError(RuntimeError):
    """``torch.compile`` could not compile the update (``TrainConfig.compile_update``)."""


def _unguarded_stance() -> contextlib.AbstractContextManager[Any]:
    """A reusable context in which compiled graphs skip their guards (torch >= 2.6, where
    ``torch.compiler.set_stance`` came; before, a context that changes nothing)."""
    set_stance = getattr(torch.compiler, "set_stance", None)
    if set_stance is None:
        return contextlib.nullcontext()
    stance: contextlib.AbstractContextManager[Any] = set_stance(skip_guard_eval_unsafe=True)
    stance.__exit__(None, None, None)  # making it set the stance: put the previous one back
    return stance


HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""What stops a run (``robotkit train``'s Ctrl-C and ``kill``), held back while compiling."""


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back while ``torch.compile`` compiles or a compiled graph
    runs, then delivered to the handlers there were. The compiler catches an exception
    raised inside it (the KeyboardInterrupt that stops a run) and carries on without a
    graph, and the next unguarded call then fails ("Recompilation triggered with
    skip_guard_eval_unsafe stance") instead of the run stopping with its checkpoint. Only
    the main thread can set handlers: elsewhere (the background learner) this holds
    nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum: int, frame: object) -> None:
        pending.append(signum)

    previous = {sig: signal.signal(sig, hold) for sig in HELD_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if pending:
            signal.raise_signal(pending[0])


class CompiledStep(Generic[S, T]):
    """``step(tensors, batch, noise)`` compiled by ``torch.compile`` (inductor: one graph,
    static shapes), with a clear error where it cannot compile (inductor needs a C++
    compiler). The graph takes every tensor as one flat argument list: its guards are
    cheaper to check than a nested structure's. The list is gathered when a call brings a
    state (a NamedTuple of tensors, such as :class:`~robotkit.agents.td3.TD3Tensors`) other
    than the last one (the first call, and after a checkpoint loads), not on every call.

    Checking the graph's guards (every input's dtype, shape and strides, and that no two
    alias) costs about 0.07 ms a call here, 3% of a TD3 update. The inputs' layout only changes
    with new tensors or another batch shape, so a call checks them only then: the first
    call after a gather, or a batch of other shapes, runs with the guards (and recompiles
    if they fail); every other call runs under ``skip_guard_eval_unsafe``."""

    def __init__(self, step: Callable[[S, Batch, Tensor], T]):
        self._step = step
        self._spec: TreeSpec | None = None
        self._state: S | None = None
        self._leaves: list[Tensor] = []
        self._graph: Callable[..., T] | None = None
        self._checked_shapes: tuple[torch.Size, ...] | None = None
        """The batch and noise shapes of the last guarded call; None after a gather."""
        self._unguarded = _unguarded_stance()

    def __call__(self, state: S, batch: Batch, noise: Tensor) -> T:
        if state is not self._state:
            self._gather(state)
        shapes = (*(tensor.shape for tensor in batch), noise.shape)
        # every call holds the stop signals: one that compiles (or whose guards fail and
        # recompile) would swallow a KeyboardInterrupt, and a handler that runs inside an
        # unguarded call (Ctrl-C's) is a new frame to dynamo, which that stance refuses to
        # compile ("Recompilation triggered"): either way the run would fail instead of
        # stopping with its checkpoint
        with signals_held():
            if self._graph is None:
                result = self._compile_and_call(batch, noise)
            elif shapes == self._checked_shapes:
                with self._unguarded:
                    return self._graph(*self._leaves, *batch, noise)
            else:
                result = self._graph(*self._leaves, *batch, noise)
        self._checked_shapes = shapes
        return result

    def _compile_and_call(self, batch: Batch, noise: Tensor) -> T:
        self._graph = self._compile(cpp_wrapper=True)
        try:
            return self._first_call(batch, noise)
        except UpdateCompileError:
            # the C++ wrapper is inductor's younger code path: fall back to the Python one
            self._graph = self._compile(cpp_wrapper=False)
            try:
                result = self._first_call(batch, noise)
            except UpdateCompileError:
                self._graph = None
                raise
            warnings.warn(
                "--compile: inductor's C++ wrapper failed; compiled with the Python wrapper "
                "(about 0.2 ms more per update)",
                RuntimeWarning,
                stacklevel=2,
            )
            return result

    def _gather(self, state: S) -> None:
        spec = tree_structure(state)
        if self._spec is not None and spec != self._spec:
            raise ValueError("a CompiledStep runs on tensors of the layout it compiled")
        self._spec, self._state, self._leaves = spec, state, tree_leaves(state)
        self._checked_shapes = None

    def _compile(self, cpp_wrapper: bool) -> Callable[..., T]:
        spec, step = self._spec, self._step
        assert spec is not None
        state_count = spec.num_leaves

        def flat_step(*leaves: Tensor) -> T:
            state = tree_unflatten(list(leaves[:state_count]), spec)
            *batch, noise = leaves[state_count:]
            return step(state, Batch(*batch), noise)

        # torch.compile caches graphs per code object, and every CompiledStep's flat_step
        # shares one: give each its own, or the critic's and the combined step's graphs
        # would sit in one cache and every call would check both guard sets
        code = flat_step.__code__.replace(co_name=f"flat_{step.__name__}")
        flat = types.FunctionType(
            code, flat_step.__globals__, code.co_name, None, flat_step.__closure__
        )
        options: dict[str, str | int | bool | Callable[..., Any]] = {
            "cpp_wrapper": cpp_wrapper,
            # inductor's graph patterns turn a float32 product plus its bias into addmm, which
            # on CPU first copies the bias, broadcast, into the whole output; without them
            # the add fuses into the loop after the product (a TD3 update 1.5-3.5% faster)
            "pattern_matcher": False,
        }
        return torch.compile(flat, fullgraph=True, dynamic=False, options=options)

    def _first_call(self, batch: Batch, noise: Tensor) -> T:
        assert self._graph is not None
        try:
            return self._graph(*self._leaves, *batch, noise)
        except Exception as error:
            cause = type(error.__cause__ or error).__name__
            raise UpdateCompileError(
                f"--compile: torch.compile could not compile the TD3 update ({cause}); it needs "
                "a working C++ compiler and Python headers (g++ or clang, or set CXX; "
                "python3-dev): train without --compile, or set TORCHDYNAMO_VERBOSE=1 to see "
                "the compiler's output"
            ) from error


PROBE_UPDATES = 60
"""Timed updates of each form (eager, then compiled) before ``--compile`` auto decides."""
PROBE_MARGIN = 0.03
"""Compiled updates must be this much faster than eager ones to be kept (the timings of a
busy machine wander by a few per cent)."""


class CompileProbe:
    """``--compile`` auto: time eager updates, then compiled ones, and keep the faster.

    The first :data:`PROBE_UPDATES` updates run eagerly, the next ones compiled: the first
    compiled update of each kind compiles and is not timed. Updates with and without the
    delayed actor step differ in cost, so each kind is compared by its median time, and a
    cycle of ``policy_delay`` updates weighs them as training will. A one-off timing of one
    product was too noisy to decide on (``robotkit.train.cpu``); medians of whole updates
    in the run itself, on its own batches, are what the decision is about.
    """

    def __init__(self, policy_delay: int, updates: int | None = None) -> None:
        self.policy_delay = policy_delay
        self.updates = PROBE_UPDATES if updates is None else updates
        self.eager: tuple[list[float], list[float]] = ([], [])
        """Seconds of eager updates: (critic only, critic and actor)."""
        self.compiled: tuple[list[float], list[float]] = ([], [])
        self._compiled_calls = [0, 0]

    @property
    def compiling(self) -> bool:
        """Whether the updates from now on are to run compiled (the eager ones are timed)."""
        return sum(map(len, self.eager)) >= self.updates

    def record(self, delayed: bool, seconds: float) -> bool | None:
        """Note one update's time; once both forms are timed, whether to compile."""
        kind = int(delayed)
        if not self.compiling:
            self.eager[kind].append(seconds)
            return None
        self._compiled_calls[kind] += 1
        if self._compiled_calls[kind] > 1:  # the first call of each kind compiled its graph
            self.compiled[kind].append(seconds)
        if sum(map(len, self.compiled)) < self.updates:
            return None
        return self.cycle_s(self.compiled) < (1.0 - PROBE_MARGIN) * self.cycle_s(self.eager)

    def cycle_s(self, times: tuple[list[float], list[float]]) -> float:
        """Seconds of one cycle of ``policy_delay`` updates, from the kinds' medians."""
        critic_only, with_actor = (statistics.median(t) if t else 0.0 for t in times)
        return (self.policy_delay - 1) * critic_only + with_actor

    def summary(self, compiled: bool) -> str:
        """One line: both forms' time per update and the choice."""
        eager, fast = (
            self.cycle_s(t) / self.policy_delay * 1e3 for t in (self.eager, self.compiled)
        )
        choice = "compiled" if compiled else "eager (compiling did not gain here)"
        return (
            f"--compile auto: an update took {eager:.2f} ms eager, {fast:.2f} ms compiled "
            f"(medians of {self.updates} each); the updates run {choice}"
        )
