"""The training configuration: one frozen dataclass, resolved and written to the run dir.

Defaults and where they come from (docs/training.md repeats this):

- TD3: Fujimoto's reference implementation (github.com/sfujim/TD3, ``main.py``/``TD3.py``,
  2019+): Adam lr 3e-4, batch 256, 256-256 ReLU nets, γ 0.99, τ 0.005, policy noise 0.2,
  noise clip 0.5, policy delay 2, Gaussian exploration noise 0.1, 25k random warm-up steps,
  evaluation every 5,000 steps over 10 episodes, 1M replay.
- R-/RA-: the paper (Algorithm 1, section IV): 3-layer GRU, hidden 128, untrained; actor
  and critic gradients clipped at 0.1; the authors' later code: ``bias=False``.
- Per robot (:data:`ROBOT_DEFAULTS`), from this kit's ablation on the pendulum twin
  (docs/training.md, "Why R-TD3 started late"): observations scaled by their operating range
  (``typical``), first layers initialised per input group, and no gradient clip for R-/RA-,
  for the TD3 family it was measured with, and for the DQN family with an update every
  step (measured on the pendulum's ±0.5 / ±0.1 action table, issue #26). Other robots and
  families keep ``bounds``, ``fan-in``, the paper's 0.1 clip and DQN's update every 10 steps
  until measured.
- SAC: Haarnoja et al. 2018 ("SAC: algorithms and applications"): lr 3e-4 for actor,
  critics and temperature, batch 256, τ 0.005, target entropy −dim(A).
- DDPG: Fujimoto's ``OurDDPG.py`` (TD3 repo): lr 3e-4, batch 256, τ 0.005, one critic,
  exploration noise 0.1, here with the same 256-256 nets as TD3 for a fair comparison.
- DQN: CleanRL's ``dqn.py`` (classic control): lr 2.5e-4, batch 128, ε from 1 to 0.05 over
  half the run, one update every 10 steps, 10k warm-up steps; a hard target update every
  2,000 steps (CleanRL: 500); Double-DQN targets (van Hasselt et al. 2016).
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotkit.agents.exploration import EXPLORATION_NOISES
from robotkit.agents.networks import FEATURE_INITS
from robotkit.agents.registry import ALGORITHMS, get_algo
from robotkit.realtime import check_priority
from robotkit.robots import get_robot
from robotkit.robots.base import format_steps
from robotkit.targets import TWIN, Task, is_twin, parse_task
from robotkit.train.cpu import compiler_available, cpu_info
from robotkit.train.planner_seed import PLANNER, check_planner_seed, planner_episodes

OBSERVATION_NORMS = ("bounds", "typical", "none")


PROBE_MIN_UPDATES = 50_000
"""``--compile`` auto probes only runs of at least this many updates: a compile of 20-60 s
pays back a 10% faster update (~0.7 ms on the AMD CPU) over about 30k-90k updates."""


def auto_compile(family: str, precision: str, fast_path: bool, updates: int) -> bool | None:
    """``--compile`` auto for a run of ``updates`` gradient updates: True where the TD3
    family's fast update runs its products in bfloat16 (compiling measured 1.5x there);
    None (decide by a probe at start, ``robotkit.agents.fast.compiled.CompileProbe``) for a
    float32 run long enough to pay back a compile; False otherwise, or without a compiler."""
    if family != "td3" or not fast_path or not compiler_available():
        return False
    if precision == "bfloat16":
        return True
    return None if updates >= PROBE_MIN_UPDATES else False


NO_SEED = "none"
"""``--seed-replay none``: the replay starts empty."""
PLANNER_MIN_STEPS = 100_000
"""The robot's default seeding (the planner's 40 episodes, a few minutes of planning) applies
to runs of at least this many steps: a tenth or less of the run's transitions, and no
planning for short or test runs."""


Setting = tuple[object, object, object]
"""A setting's value in a config, its robot's default and the general default."""


@dataclass(frozen=True)
class RobotDefaults:
    """Defaults that depend on the robot, each with the evidence behind it."""

    observation_norm: str = "bounds"
    feature_init: str = "fan-in"
    gru_grad_clip: float = 0.1
    """Gradient clip of R-/RA- algorithms (the paper's 0.1)."""
    families: tuple[str, ...] = ()
    """Update rules these defaults were measured with; the others keep the general ones."""
    source: str = "the paper and PyTorch's defaults"
    seed_replay: str = NO_SEED
    """What a run on the robot's plain twin of at least :data:`PLANNER_MIN_STEPS` steps
    starts its replay with (``none``: empty; every other run starts empty too)."""
    seed_replay_source: str = ""
    seed_replay_families: tuple[str, ...] = ("td3",)
    """Update rules whose runs take ``seed_replay``; the others start empty."""
    dqn_update_every: int = 10
    """DQN family: env steps between gradient updates (CleanRL's 10)."""
    dqn_source: str = "CleanRL's dqn.py"


ROBOT_DEFAULTS = {
    "pendulum": RobotDefaults(
        observation_norm="typical",
        feature_init="per-group",
        gru_grad_clip=0.0,
        families=("td3", "dqn"),
        source="ablation on the pendulum twin, seed 0 (docs/training.md): R-TD3 found the "
        "swing-up at 65k steps instead of after 100k",
        dqn_update_every=1,
        dqn_source="issue #26, bench/README_train.md: R-DQN with these settings and an update "
        "every step, on the +-0.5/+-0.1 action table, 200k steps, 3 seeds: final -416.3 +- "
        "139.8, 2/3 above -500 (best -410.1 / -362.4 / -227.7), against -2,113.8 +- 38.0, 0/3 "
        "with CleanRL's update every 10 steps, bounds, fan-in and the paper's 0.1 clip",
        seed_replay=PLANNER,
        seed_replay_source="issue #26, bench/README_train.md: R-TD3 seeded with 40 planner "
        "episodes, 200k steps on the default twin, 3 seeds: final -225.4 +- 6.8, best -170.8, "
        "3/3 solved, against -332.8 +- 46.0, -271.6, 0/3 from scratch",
    ),
}
"""Robots whose defaults differ from :class:`RobotDefaults`'."""

GYM_TASK_DEFAULTS = RobotDefaults(
    observation_norm="none",
    families=("td3", "sac", "ddpg", "dqn"),
    source="Fujimoto's TD3 and CleanRL train Gymnasium's tasks on raw observations (their "
    "bounds are mostly infinite); the paper's 0.1 clip for R-/RA-",
)
"""Defaults of ``gym:<env id>`` tasks."""


WARMUP_MAX_FRACTION = 0.25
"""A default warm-up (``--warmup-steps`` not given) takes at most this fraction of the run:
the algorithm's own figure (TD3: 25,000; DQN: 10,000) from 100,000 steps up (TD3's 200k
default run and its published figures keep 25k), a quarter of shorter runs, which the fixed
25k would leave with nothing learned (this kit's 20k-step Table I runs used 5k)."""


FINE_TUNE_WARMUP = 5_000
"""Steps the loaded policy plays before the first update of a run started ``init_from``
another's checkpoint (``--warmup-steps`` not given): ten pendulum episodes, so that the first
batches are not all one episode's (at most a quarter of the run, as other warm-ups)."""


def default_warmup(family: str, steps: int, fine_tuning: bool = False) -> int:
    """Warm-up steps of a run of ``steps`` env steps when none are given: random actions,
    or the loaded policy's where the run is ``fine_tuning``."""
    full = FINE_TUNE_WARMUP if fine_tuning else 10_000 if family == "dqn" else 25_000
    return min(full, int(steps * WARMUP_MAX_FRACTION))


LEARNERS = ("auto", "inline", "thread")

RESUMABLE_FIELDS = (
    "steps",
    "device",
    "compile_update",
    "device_patience_s",
    "control_priority",
)
"""What a resumed run may change: how far it goes, where it runs, how long it waits for a
silent device, the control loop's scheduling and whether the update is compiled.
Everything else shapes the run and stays as recorded."""

MATMUL_PRECISIONS = ("auto", "float32", "bfloat16")

POSITIVE_FIELDS = (
    "steps",
    "batch_size",
    "buffer_size",
    "eval_interval",
    "eval_episodes",
    "checkpoint_interval",
    "encoder_hidden",
    "encoder_layers",
    "stack_k",
    "policy_delay",
    "update_every",
    "torch_threads",
    "n_step",
    "updates_per_step",
)
"""Count fields that must be at least 1 (None: resolved later)."""

FAMILY_FIELDS = {
    "exploration": ("--exploration-noise", ("td3", "ddpg")),
    "exploration_noise": ("--exploration-std", ("td3", "ddpg")),
    "policy_noise": ("--policy-noise", ("td3",)),
    "noise_clip": ("--noise-clip", ("td3",)),
    "policy_delay": ("--policy-delay", ("td3",)),
    "tau": ("--tau", ("td3", "ddpg", "sac")),
}
"""Fields only some update rules read: each one's flag and the families that read it. Set
to anything but its default on another algorithm, one is refused rather than ignored (as
a recorded setting that did nothing)."""


def warn_emulated_bfloat16() -> None:
    """Warn that bfloat16 was asked for on a CPU that emulates it."""
    warnings.warn(
        f"--matmul-precision bfloat16 on a CPU without native bfloat16 ({cpu_info().summary()}):"
        " emulated bfloat16 trained about 20x slower than float32 on such a CPU "
        "(6 against 104-116 steps/s); use --matmul-precision auto or float32",
        RuntimeWarning,
        stacklevel=3,
    )


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on. ``None`` fields take the algorithm's default
    in :meth:`resolved`; the run directory's ``config.json`` holds the resolved values."""

    robot: str = "pendulum"
    """Robot name (``robotkit envs`` lists them)."""
    algo: str = "r-td3"
    """Algorithm: td3, r-td3, ra-td3, stack-td3, sac, ddpg, dqn, r-dqn."""
    steps: int = 200_000
    """Total env steps of the run (warm-up included)."""
    seed: int = 0
    """Seeds the networks, exploration, replay sampling and the training env."""
    device: str = "twin"
    """Device URL passed to ``gymnasium.make(..., device=...)``."""
    discrete_steps: tuple[float, ...] | None = None
    """DQN family: the command change of each discrete action the run trains with, recorded
    from the robot's table (``RobotSpec.discrete_steps``) so that a run made with another
    table is refused rather than driven with this one (:func:`check_discrete_steps`); ``()``
    in a run recorded before the field existed; ``None`` for continuous algorithms."""

    # -- the update rules --------------------------------------------------------------
    warmup_steps: int | None = None
    """Random-action steps before learning starts (TD3: 25,000; DQN: 10,000), at most a
    quarter of ``steps`` by default (:data:`WARMUP_MAX_FRACTION`)."""
    batch_size: int | None = None
    """Minibatch size (256; DQN 128)."""
    learning_rate: float | None = None
    """Adam learning rate of every network (3e-4; DQN 2.5e-4)."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of actor and critic."""
    feature_init: str | None = None
    """Initialisation of actor's and critic's first layer (``robotkit.agents.networks``):
    ``fan-in`` (PyTorch's) or ``per-group`` (history inputs and current inputs each at
    their own fan-in); default per robot (:data:`ROBOT_DEFAULTS`)."""
    gamma: float = 0.99
    """Discount factor."""
    n_step: int = 1
    """Env steps each replayed target spans before it bootstraps (``--n-step``;
    ``robotkit.train.replay``); 1 is the one-step target of every algorithm's paper."""
    tau: float = 0.005
    """Polyak factor of the target networks (continuous algorithms)."""
    policy_noise: float = 0.2
    """TD3 target policy smoothing noise (std, in action units)."""
    noise_clip: float = 0.5
    """TD3 clip of the target smoothing noise."""
    policy_delay: int = 2
    """TD3: critic updates per actor and target update."""
    exploration_noise: float = 0.1
    """TD3/DDPG: per-step std of the noise added to actions while collecting
    (``--exploration-std``)."""
    exploration: str = "gaussian"
    """TD3/DDPG: the colour of that noise, ``gaussian`` (white), ``pink`` or ``ou``
    (``robotkit.agents.exploration``; ``--exploration-noise``)."""
    grad_clip: float | None = None
    """Max gradient norm of actor and critic, 0 for none; default R-/RA-: 0.1 (the
    paper) or the robot's (:data:`ROBOT_DEFAULTS`), others: 0 (as their authors)."""
    update_every: int | None = None
    """Env steps between gradient updates (1; DQN 10, on the pendulum 1:
    :data:`ROBOT_DEFAULTS`)."""
    updates_per_step: int = 1
    """Gradient updates each time they are due (``--updates-per-step``: the update-to-data
    ratio of REDQ and DroQ, with ``update_every`` 1)."""
    buffer_size: int = 1_000_000
    """Replay capacity in transitions."""
    target_update_interval: int = 2_000
    """DQN: env steps between hard target-network copies (CleanRL: 500 for CartPole; the
    pendulum learned steadier with 2,000 in our runs)."""
    epsilon_start: float = 1.0
    """DQN: initial exploration rate."""
    epsilon_end: float = 0.05
    """DQN: final exploration rate."""
    exploration_fraction: float = 0.5
    """DQN: fraction of the run over which ε decays linearly."""

    # -- the feature encoder -------------------------------------------------------------
    observation_norm: str | None = None
    """``bounds``: map each observation field's [low, high] to [-1, 1]; ``typical``: each
    field's operating range (``ObservationField.typical``) to [-1, 1]; ``none``: raw.
    Default per robot (:data:`ROBOT_DEFAULTS`)."""
    encoder_hidden: int = 128
    """GRU hidden width (the paper: 128; 256 for complex tasks)."""
    encoder_layers: int = 3
    """GRU layers (the paper: 3)."""
    recurrent_scale: float = 1.0
    """Factor on the GRU's recurrent weights after init (< 1: shorter memory)."""
    encoder_input_scale: float = 1.0
    """Factor on the GRU's input weights after init (``GRUSpec.input_scale``)."""
    encoder_seed: int | None = None
    """Seed of the GRU's weights (default: ``seed``)."""
    stack_k: int = 4
    """stack-td3: observations concatenated."""

    # -- evaluation, checkpoints, threads ----------------------------------------------------
    eval_interval: int = 5_000
    """Env steps between evaluations (the paper and TD3: 5,000)."""
    eval_episodes: int = 10
    """Episodes per evaluation, without exploration, on a separately seeded env."""
    checkpoint_interval: int = 10_000
    """Env steps between checkpoints (a kill loses at most this many)."""
    torch_threads: int = 1
    """``torch.set_num_threads``: one is fastest for these small networks."""
    device_patience_s: float = 120.0
    """How long a device that went silent is waited for (reconnecting with backoff) before
    the run stops, checkpoint saved; 0 stops at once. 120 s covers a router's or a broker's
    restart and a board's reboot (``robotkit.train.link``)."""
    control_priority: int = 0
    """0: the control loop is scheduled as any thread. 1-99: on Linux it runs under
    ``SCHED_RR`` at this priority, so a busy host's other work cannot delay an action on a
    real robot; the learner thread stays ordinary (``robotkit.realtime``). Needs root or
    an ``rtprio`` limit; refused with a clear error otherwise."""
    tune_allocator: bool = True
    """Raise glibc's malloc trim/mmap thresholds for the process (``robotkit.train.speed``)."""
    flush_denormals: bool = True
    """Compute subnormal floats as zero on the training threads, which x86 CPUs otherwise do
    tens of times slower (``robotkit.train.speed``); this also covers the twin's physics."""
    matmul_precision: str = "auto"
    """TD3 family: ``bfloat16`` runs the hidden-to-hidden matrix products of actor and critics
    in bfloat16 with float32 accumulation (several times faster on CPUs with AVX512-BF16 or
    AMX; ``robotkit.agents.fast.gradients``); everything else stays float32. ``auto`` (default)
    takes bfloat16 only where the CPU multiplies it natively (``robotkit.train.cpu``): where
    it is emulated it is 20-30x slower. The resolved config records the choice."""
    compile_update: bool | None = None
    """TD3 family: compile each update with ``torch.compile`` (inductor), which fuses its
    elementwise work and Adam into a few loops: faster steps after a compile of ~20-60 s
    (cached on disk for later runs). Needs a C++ compiler. ``None`` (auto, the default):
    compile where the products run in bfloat16 and a compiler is found (there compiling
    gave 1.5x); in float32, where the gain depends on the CPU (0-15% on a 2-core AMD EPYC),
    a run of at least :data:`PROBE_MIN_UPDATES` updates stays ``None`` in the resolved
    config: its first updates time eager against compiled ones and keep the faster
    (``robotkit.agents.fast.compiled.CompileProbe``, which logs its figures); shorter runs
    stay eager. Does not shape the run: a resume may switch it."""
    fast_path: bool = True
    """TD3 family: train with the hand-written, fused update (on) or with its autograd
    reference (``robotkit.agents.reference``; off: float32, eager, slower), to settle any
    doubt about the fast path by a run."""
    seed_replay: str | None = None
    """What the replay starts with: ``none`` (empty), a run directory (its replay; its
    encoder is adopted too), a rollout's transitions (``robotkit rollout
    --save-transitions``), or ``planner[:N]``: the sampling planner plays N episodes (40) on
    the run's twin first (``robotkit.train.planner_seed``). ``None``: the robot's default
    (:class:`RobotDefaults`): ``planner`` for the pendulum's TD3 family on the plain twin
    from :data:`PLANNER_MIN_STEPS` steps on, ``none`` otherwise."""
    init_from: str | None = None
    """A checkpoint folder (``RUN/checkpoints/step_*``) whose networks, optimiser state and
    encoder the run starts from instead of random weights: fine-tuning
    (``robotkit.train.init_from``). The replay still starts as ``seed_replay`` says, and the
    warm-up is played by the loaded policy."""
    learner: str = "auto"
    """Where gradient updates run: ``inline`` (between env steps; reproducible), ``thread``
    (beside the control loop, so an update never stretches a fixed control period), or
    ``auto``: ``thread`` on a real device, ``inline`` on the twin."""

    def resumed_with(self, changes: TrainConfig) -> TrainConfig:
        """This (stored) config of a run being resumed, with the fields that may change on
        a resume (:data:`RESUMABLE_FIELDS`) taken from ``changes``; validated."""
        updated = dataclasses.replace(
            self, **{name: getattr(changes, name) for name in RESUMABLE_FIELDS}
        )
        if updated.compile_update is None:
            family = get_algo(updated.algo).family
            compiled = auto_compile(
                family, updated.matmul_precision, updated.fast_path, updated.planned_updates()
            )
            updated = dataclasses.replace(updated, compile_update=compiled)
        updated.validate()
        return updated

    def planned_updates(self) -> int:
        """Gradient updates the run makes from its start: ``updates_per_step`` at each step
        from the warm-up's last on (and the batch's size) that ``update_every`` divides,
        as the loop makes them (a resolved config's fields)."""
        assert self.warmup_steps is not None and self.update_every is not None
        assert self.batch_size is not None
        every = self.update_every
        first = -(-max(self.warmup_steps, self.batch_size) // every) * every
        due = len(range(first, self.steps + 1, every))
        return due * self.updates_per_step

    @property
    def task(self) -> Task:
        """``robot`` parsed: a robot of the kit or a Gymnasium env."""
        return parse_task(self.robot)

    @property
    def on_twin(self) -> bool:
        """Whether ``device`` is the in-process twin (False for a board, or an unknown URL
        that opening the device then reports)."""
        return is_twin(self.device)

    def replay_seed(self) -> str | None:
        """The ``seed_replay`` the run starts from, None for an empty replay."""
        return None if self.seed_replay in (None, NO_SEED) else self.seed_replay

    def learner_thread(self) -> bool:
        """Whether updates run on a thread beside the control loop."""
        if self.learner == "auto":
            return not self.on_twin
        return self.learner == "thread"

    def resolved(self) -> TrainConfig:
        """The config with every ``None`` default filled in for its algorithm; validated."""
        info = get_algo(self.algo)
        dqn = info.family == "dqn"
        changes: dict[str, Any] = {}

        def default(name: str, value: Any) -> None:
            if getattr(self, name) is None:
                changes[name] = value

        default("warmup_steps", default_warmup(info.family, self.steps, self.init_from is not None))
        default("batch_size", 128 if dqn else 256)
        default("learning_rate", 2.5e-4 if dqn else 3e-4)
        default("encoder_seed", self.seed)
        if info.discrete:
            default("discrete_steps", get_robot(self.robot).discrete_steps)
        elif self.discrete_steps is not None:
            raise ValueError(f"{self.algo} acts continuously: it takes no discrete_steps")
        robot = self.robot_defaults()
        default("update_every", robot.dqn_update_every if dqn else 1)
        default("grad_clip", robot.gru_grad_clip if info.encoder.startswith("gru") else 0.0)
        plain_twin = self.device == TWIN and self.steps >= PLANNER_MIN_STEPS
        seeded = plain_twin and info.family in robot.seed_replay_families
        default("seed_replay", robot.seed_replay if seeded else NO_SEED)
        default("observation_norm", robot.observation_norm)
        default("feature_init", robot.feature_init)
        precision = self.matmul_precision
        if precision == "auto":
            native = info.family == "td3" and self.fast_path and cpu_info().native_bfloat16
            precision = changes["matmul_precision"] = "bfloat16" if native else "float32"
        elif precision == "bfloat16" and not cpu_info().native_bfloat16:
            warn_emulated_bfloat16()
        config = dataclasses.replace(self, hidden=tuple(self.hidden), **changes)
        if self.compile_update is None:
            compiled = auto_compile(
                info.family, precision, self.fast_path, config.planned_updates()
            )
            config = dataclasses.replace(config, compile_update=compiled)
        config.validate()
        config._check_family_fields()  # a new run's; a recorded one resumes as it was made
        return config

    def robot_defaults(self) -> RobotDefaults:
        """The defaults this run's robot (or Gymnasium task) and update rule take."""
        robot = GYM_TASK_DEFAULTS if self.task.is_gym else ROBOT_DEFAULTS.get(self.robot)
        if robot is None or get_algo(self.algo).family not in robot.families:
            return RobotDefaults()
        return robot

    def default_notes(self) -> list[str]:
        """For a resolved config, one line for each group of its settings that holds its
        robot's own default rather than the general one, with the evidence for it
        (``robotkit train --dry-run`` prints them)."""
        robot, general = self.robot_defaults(), RobotDefaults()
        info = get_algo(self.algo)
        shaping: dict[str, Setting] = {
            "observation_norm": (
                self.observation_norm,
                robot.observation_norm,
                general.observation_norm,
            ),
            "feature_init": (self.feature_init, robot.feature_init, general.feature_init),
        }
        if info.encoder.startswith("gru"):
            shaping["grad_clip"] = (self.grad_clip, robot.gru_grad_clip, general.gru_grad_clip)
        seeding: dict[str, Setting] = {
            "seed_replay": (self.seed_replay, robot.seed_replay, general.seed_replay)
        }
        notes = [_note(shaping, robot.source), _note(seeding, robot.seed_replay_source)]
        if info.family == "dqn":
            updates: dict[str, Setting] = {
                "update_every": (
                    self.update_every,
                    robot.dqn_update_every,
                    general.dqn_update_every,
                )
            }
            notes.append(_note(updates, robot.dqn_source))
        return [note for note in notes if note]

    def _check_family_fields(self) -> None:
        """ValueError for an option set on an algorithm whose update rule does not read it
        (``--policy-noise`` on SAC would otherwise be recorded and ignored)."""
        family = get_algo(self.algo).family
        for name, (flag, families) in FAMILY_FIELDS.items():
            default = TrainConfig.__dataclass_fields__[name].default
            if family not in families and getattr(self, name) != default:
                users = [algo for algo, info in ALGORITHMS.items() if info.family in families]
                raise ValueError(
                    f"{self.algo} does not use {flag} (only {', '.join(users)} do): leave it out"
                )

    def validate(self) -> None:
        """Raise a one-line ValueError for a value no run can use."""
        get_algo(self.algo)
        for name in POSITIVE_FIELDS:
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"{name.replace('_', '-')} must be at least 1, got {value}")
        if self.warmup_steps is not None and self.warmup_steps < 0:
            raise ValueError(f"warmup-steps must be >= 0, got {self.warmup_steps}")
        self._check_inputs()
        self._check_fast_path()
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError("gamma and tau must lie in (0, 1]")
        if self.grad_clip is not None and self.grad_clip < 0:
            raise ValueError(f"grad-clip must be >= 0 (0: no clipping), got {self.grad_clip}")
        if not self.encoder_input_scale > 0 or not self.recurrent_scale > 0:
            raise ValueError(
                "encoder-input-scale and recurrent-scale must be positive, got "
                f"{self.encoder_input_scale} and {self.recurrent_scale}"
            )
        if self.exploration not in EXPLORATION_NOISES:
            raise ValueError(
                f"exploration-noise must be one of {', '.join(EXPLORATION_NOISES)}, "
                f"got {self.exploration!r}"
            )
        if not self.exploration_noise >= 0:
            raise ValueError(f"exploration-std must be >= 0, got {self.exploration_noise}")
        if not self.device_patience_s >= 0:
            raise ValueError(f"device-patience must be >= 0 s, got {self.device_patience_s}")
        check_priority(self.control_priority)
        planned = planner_episodes(self.replay_seed())
        if planned is not None:
            check_planner_seed(self.robot, self.device, planned)
        if self.control_priority and self.learner in LEARNERS and not self.learner_thread():
            raise ValueError(
                "--control-priority with the updates inline would run them at real-time "
                "priority and hold a core from the rest of the host: use --learner thread "
                "(auto on a real device)"
            )
        if self.learner not in LEARNERS:
            raise ValueError(f"learner must be one of {', '.join(LEARNERS)}, got {self.learner!r}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden sizes must be positive, got {self.hidden}")

    def _check_inputs(self) -> None:
        """The first layers' init, the task's device and the observations' scaling."""
        if self.feature_init is not None and self.feature_init not in FEATURE_INITS:
            raise ValueError(
                f"feature-init must be one of {', '.join(FEATURE_INITS)}, got {self.feature_init!r}"
            )
        if self.task.is_gym and self.device != TWIN:
            raise ValueError(f"{self.robot} is a Gymnasium task: it has no --device")
        if self.observation_norm in ("bounds", "typical"):
            spec = get_robot(self.robot)
            bounds = np.concatenate([spec.observation_low, spec.observation_high])
            if not np.all(np.isfinite(bounds)):
                raise ValueError(
                    f"{self.robot}'s observation bounds are not all finite; use "
                    "--observation-norm none"
                )
        if self.observation_norm is not None and self.observation_norm not in OBSERVATION_NORMS:
            raise ValueError(
                f"observation-norm must be one of {', '.join(OBSERVATION_NORMS)}, "
                f"got {self.observation_norm!r}"
            )

    def _check_fast_path(self) -> None:
        """The options only the TD3 family's fast update has."""
        if self.matmul_precision not in MATMUL_PRECISIONS:
            raise ValueError(
                f"matmul-precision must be one of {', '.join(MATMUL_PRECISIONS)}, "
                f"got {self.matmul_precision!r}"
            )
        if not self.fast_path and (self.compile_update or self.matmul_precision == "bfloat16"):
            raise ValueError(
                "--fast-path off trains the float32 eager reference: drop --compile and "
                "--matmul-precision bfloat16"
            )
        td3_only = {
            f"matmul-precision {self.matmul_precision}": self.matmul_precision
            not in ("float32", "auto"),
            "--compile": self.compile_update,
            "--fast-path off": not self.fast_path,
        }
        for option, chosen in td3_only.items():
            if chosen and get_algo(self.algo).family != "td3":
                raise ValueError(
                    f"{option} is implemented for the TD3 family "
                    f"(td3, r-td3, ra-td3, stack-td3), not {self.algo}"
                )

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_json(cls, text: str) -> TrainConfig:
        data = json.loads(text)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"config has unknown fields: {', '.join(unknown)}")
        if "hidden" in data:
            data["hidden"] = tuple(data["hidden"])
        if data.get("discrete_steps") is not None:
            data["discrete_steps"] = tuple(data["discrete_steps"])
        elif "discrete_steps" not in data and _is_discrete(data.get("algo", cls.algo)):
            data["discrete_steps"] = ()  # a discrete run recorded before its table was
        # runs recorded before the field existed were initialised as PyTorch does
        data.setdefault("feature_init", "fan-in")
        # before robots had a default seeding, a recorded null meant an empty replay
        if data.get("seed_replay") is None:
            data["seed_replay"] = NO_SEED
        return cls(**data)


def _note(settings: dict[str, Setting], source: str) -> str:
    """``name value, ...: source`` for the settings whose (value, robot's default,
    general default) show the robot's own default in use; "" when none does."""
    own = [
        f"{name} {value}"
        for name, (value, robot, general) in settings.items()
        if value == robot and robot != general
    ]
    return f"{', '.join(own)}: {source}" if own else ""


def _is_discrete(algo: str) -> bool:
    """Whether ``algo`` is a known algorithm that acts through a discrete action table."""
    try:
        return get_algo(algo).discrete
    except ValueError:  # an unknown name: ``resolved()`` reports it
        return False


def check_discrete_steps(config: TrainConfig, source: str) -> None:
    """ValueError unless ``config`` (a discrete run's, read from ``source``) was trained on
    the action table its robot has in this robotkit: the Q-network's outputs are indices
    into that table, so another table would drive the robot with other commands than the
    ones it learned. Continuous algorithms pass."""
    if not _is_discrete(config.algo):
        return
    if not config.discrete_steps and config.task.is_gym:
        return  # a Gymnasium env's own action indices, which never changed
    table = get_robot(config.robot).discrete_steps
    if config.discrete_steps == table:
        return
    current = format_steps(table)
    if not config.discrete_steps:
        raise ValueError(
            f"{source} does not record the discrete action table it was trained on (made "
            f"before robotkit recorded it; until protocol 3 the {config.robot} stepped its "
            f"command by +-0.2 / +-0.05, now {current}); train it again"
        )
    raise ValueError(
        f"{source} was trained on the discrete steps {format_steps(config.discrete_steps)}, "
        f"this robotkit's {config.robot} steps its command by {current}: its actions would "
        "mean other commands; train it again"
    )
