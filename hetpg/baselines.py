"""Model-free baselines: stable-baselines3's SAC and PPO on the suite's Gymnasium ids, scored as
the model-based learner is scored.

    from hetpg import baselines
    settings = baselines.Settings(domain="point", agent="sac", seed=0, episodes=2000)
    baselines.train("runs/point-sac-s0", settings)      # resumable: the same call continues

What the agent sees and does (``make_env``): the Gymnasium id of the domain
(``envs.gym.ENV_IDS``), its observation mapped to the learner's policy input, the observed model
state minus the goal state (``ObservedState``: the USBL position plus proprioception, exactly
``hetpg.domains.Domain.observe``; clipped to +-``OBSERVATION_LIMIT``, without which SAC's
networks turn to NaN on the USBL's far-field noise), and its action scaled to [-1, 1]
(``gymnasium.wrappers.RescaleAction``, what SB3 expects of a continuous action). Episodes start
at the paper's fixed start and end truncated at the task's T, as the learner's evaluation
episodes do; the reward is the environment's own, on the true position.

How it is scored (``evaluate``): after every ``eval_every`` training episodes (default 10, the
learner's N = 10 per update), one deterministic episode from the fixed start with the
evaluation seed the learner uses after the same number of updates
(``hetpg.pg.update_seeds(seed, k).evaluation``), through the learner's own episode loop
(``hetpg.data.collect``): its true return, final and closest true distance to the goal. Row k
of metrics.csv (column ``update`` = k) is the evaluation after k * eval_every training
episodes; row 0 is the untrained agent. The training tables' success rules then apply
unchanged (``hetpg.experiments.training``).

Settings (``SETTINGS``): "default", the agent's documented defaults; "zoo", the one published
tuned setting of rl-baselines3-zoo for the task most like ours (a short-horizon continuous
control task with a dense quadratic cost): SAC's Pendulum-v1 entry (learning rate 1e-3) and
PPO's Reacher-v2 entry (a reaching task rewarded by the distance to a target; with
``VecNormalize`` of observations and rewards, as the zoo's ``normalize: true``, its discount
the entry's gamma as the zoo's own training script sets it);
"normalized", the documented defaults under stable-baselines3's own ``VecNormalize`` of
observations and rewards (its defaults), the wrapper an SB3 user adds when the reward's scale
is far from 1 (the point robot's is -722 a step at the start). It is ours, not a published
tuned setting: the two SAC settings above do not learn the point task, and their entropy
coefficient runs away (docs/results.md).

A run directory:

    <run>/config.json     the settings, and the stable-baselines3 and torch versions
    <run>/metrics.csv     one row per evaluation (``METRIC_COLUMNS``)
    <run>/checkpoint.pt   the agent's tensors, optimiser states, replay buffer (SAC) and
                          normalisation statistics, at the end of a training episode
    <run>/.lock           held by the one process writing the run

The checkpoint is a ``torch.save`` of tensors, numbers and strings only, read back with
``torch.load(weights_only=True)``, which refuses anything else: like the learner's run
directories, nothing in it can run code (SB3's own ``save`` pickles objects). A resumed run
continues from its checkpoint: the agent, its optimisers, its buffer and its counters are
restored. SAC's checkpoints are taken at an episode's start, between two rollouts, and hold
every random stream too (torch's, numpy's global one that samples the replay buffer, the
task's, the USBL plugin's [seed, counter], the action space's) with the env's state: a resumed
SAC run, or one continued to a larger budget, is the bit-for-bit twin of the uninterrupted run.
PPO's checkpoint is taken at once, mid-rollout, and drops the part of the rollout it had
collected; a resumed PPO run (and a SAC run from a checkpoint written before 2026-12-25, which
lacks the streams) is reseeded (``make_agent``'s `stream`): a valid run of the same settings,
not the uninterrupted one's twin. A run stopped before its first trained episode (its
checkpoint holds only the evaluation at 0 episodes) starts again as new, so it is the twin.
Needs the ``baselines`` extra: ``pip install "hetpg[baselines]"``.
"""

import dataclasses
import functools
import io
import json
import pathlib
import time

import numpy as np

from hetpg import checks, domains, files, runs
from hetpg.data import collect
from hetpg.pg import _INITIAL_EVALUATION, episode_returns, update_seeds

AGENTS = ("sac", "ppo")
SETTINGS = ("default", "zoo", "normalized")
CONFIG = "config.json"
METRICS = "metrics.csv"
CHECKPOINT = "checkpoint.pt"
LOCK = ".lock"
FORMAT = "hetpg.baseline"
VERSION = 2
# Older versions this one still reads, each with the (agent, setting) pairs whose runs it trained
# differently (refused). 2: the zoo PPO's VecNormalize discounts rewards with the entry's gamma
# (0.9), as rl-baselines3-zoo's ExperimentManager does; 1 left SB3's default 0.99.
CHANGED_SINCE = {1: frozenset({("ppo", "zoo")})}
METRIC_COLUMNS = ("update", "episodes", "timesteps", "true_return", "final_distance",
                  "closest_distance", "train_seconds")
CHECKPOINT_SECONDS = 120.0  # at most this long of training is lost to a kill
# The agents' inputs are clipped here: far from the beacon the USBL position is noise of sd up to
# 1e11 m (random actions reach it in 1 of 30 point episodes), which drives SAC's networks to
# NaN within 20 episodes. 1000 m is 12x the start-to-goal distance (85 m, point and usv); a
# position that far out is noise either way (point: sd 3e43 m at 1000 m from the beacon).
OBSERVATION_LIMIT = 1000.0

# rl-baselines3-zoo's hyperparams/sac.yml and ppo.yml (entries named in the module docstring);
# "normalize" is the zoo's VecNormalize switch (whose gamma is the entry's, ``make_agent``).
ZOO = {
    "sac": dict(task="Pendulum-v1", normalize=False, kwargs=dict(learning_rate=1e-3)),
    "ppo": dict(task="Reacher-v2", normalize=True, kwargs=dict(
        n_steps=512, batch_size=32, gamma=0.9, learning_rate=0.000104019,
        ent_coef=7.52585e-08, clip_range=0.3, n_epochs=5, gae_lambda=1.0, max_grad_norm=0.9,
        vf_coef=0.950368)),
}


class BaselineError(ValueError):
    """A baseline run directory that cannot be created, resumed or read as asked."""


@dataclasses.dataclass(frozen=True)
class Settings:
    """One baseline run: `agent` ("sac" or "ppo") with `setting` (of ``SETTINGS``) on
    `domain`, seeded `seed`, for `episodes` training episodes, evaluated every `eval_every`."""

    domain: str = "point"
    agent: str = "sac"
    setting: str = "default"
    seed: int = 0
    episodes: int = 2000
    eval_every: int = 10

    def __post_init__(self):
        checks.choice("domain", self.domain, domains.NAMES)
        checks.choice("agent", self.agent, AGENTS)
        checks.choice("setting", self.setting, SETTINGS)
        checks.non_negative_int("seed", self.seed)
        checks.positive_int("episodes", self.episodes)
        checks.positive_int("eval_every", self.eval_every)
        if self.episodes % self.eval_every:
            raise checks.SettingError(
                "episodes", f"a multiple of eval_every ({self.eval_every})", self.episodes)

    @property
    def evaluations(self):
        """Evaluations after the untrained one."""
        return self.episodes // self.eval_every

    def same_run(self, other):
        """Whether `other` is this run to another budget (every setting but `episodes`)."""
        return all(getattr(self, f.name) == getattr(other, f.name)
                   for f in dataclasses.fields(self) if f.name != "episodes")


def _imports():
    try:
        import gymnasium
        import stable_baselines3
        import torch
    except ImportError as error:
        raise ImportError(f"model-free baselines need stable-baselines3: {error}. Install the "
                          'baselines extra: pip install "hetpg[baselines]"') from error
    return gymnasium, stable_baselines3, torch


def observed_input(domain, state):
    """The agent's input: the learner's policy input (observed model state minus the goal
    state), clipped to +-OBSERVATION_LIMIT, float32."""
    x = np.asarray(state, dtype=np.float64) - domain.goal_state
    return np.clip(x, -OBSERVATION_LIMIT, OBSERVATION_LIMIT).astype(np.float32)


def make_env(domain_name, seed=None):
    """The domain's Gymnasium env with the agent's view: ``ObservedState`` then actions in
    [-1, 1]. `seed`: its first reset's seed (None: unseeded)."""
    gymnasium, _, _ = _imports()
    from envs import gym as suite_gym

    domain = domains.get(domain_name)

    class ObservedState(gymnasium.ObservationWrapper):
        """The suite's dict observation as the learner's policies see it
        (``observed_input``)."""

        def __init__(self, env):
            super().__init__(env)
            self.observation_space = gymnasium.spaces.Box(
                -OBSERVATION_LIMIT, OBSERVATION_LIMIT, (domain.n_state,), np.float32)

        def observation(self, observation):
            return observed_input(domain, domain.observe(observation))

    env = gymnasium.make(suite_gym.ENV_IDS[(domain_name, "navigate")])
    env = gymnasium.wrappers.RescaleAction(ObservedState(env), -1.0, 1.0)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def make_agent(settings, stream=0):
    """A new SB3 agent for `settings` on its (vectorised, maybe normalised) training env, its
    random streams (agent and env) seeded ``seed + 1000003 stream``: 0 for a new run (and a
    SAC run resumed at an episode's start, whose streams are then put back), the evaluations
    done for a resumed one whose checkpoint lacks them (the same seed again would replay the
    episodes it already trained on)."""
    _, sb3, torch = _imports()
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)  # one core per run, as the learner's OPENBLAS_NUM_THREADS=1
    seed = settings.seed + 1_000_003 * stream
    # SB3 seeds the env with the agent's seed too (BaseAlgorithm.set_random_seed)
    vec = make_vec_env(lambda: make_env(settings.domain), n_envs=1, seed=seed)
    kwargs, normalize = {}, settings.setting == "normalized"
    if settings.setting == "zoo":
        zoo = ZOO[settings.agent]
        kwargs, normalize = dict(zoo["kwargs"]), zoo["normalize"]
    if normalize:
        # the return whose spread scales the rewards is discounted as the agent discounts:
        # rl-baselines3-zoo passes an entry's gamma on ("Use the same discount factor as for
        # the algorithm"); without one, both keep SB3's default 0.99
        gamma = {"gamma": kwargs["gamma"]} if "gamma" in kwargs else {}
        vec = VecNormalize(vec, norm_obs=True, norm_reward=True, **gamma)
    agent_class = {"sac": sb3.SAC, "ppo": sb3.PPO}[settings.agent]
    return agent_class("MlpPolicy", vec, seed=seed, device="cpu", verbose=0, **kwargs)


class AgentPolicy:
    """A trained agent as a policy of the learner's episode loop: called on the observed model
    state, deterministic, in the environment's action units (``low`` and ``high``)."""

    def __init__(self, agent, domain):
        self.agent, self.domain = agent, domain
        self.low, self.high = _action_bounds(domain.name)
        env = agent.get_env()
        self.normalize = getattr(env, "normalize_obs", None)

    def __call__(self, state):
        x = observed_input(self.domain, state)
        if self.normalize is not None:
            x = self.normalize(x)
        action, _ = self.agent.predict(x, deterministic=True)
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        return self.low + (action + 1.0) * (self.high - self.low) / 2.0


@functools.cache
def _action_bounds(domain_name):
    spec = domains.get(domain_name).make_env().action_spec()
    return np.asarray(spec.minimum, np.float64), np.asarray(spec.maximum, np.float64)


def evaluate(agent, domain_name, seed, k):
    """Evaluation `k` of a run seeded `seed`: one deterministic episode from the fixed start,
    noise seed ``update_seeds(seed, k).evaluation`` (the learner's after k updates: k = 0 uses
    its initial evaluation's). {true_return, final_distance, closest_distance}."""
    domain = domains.get(domain_name)
    eval_seed = update_seeds(seed, _INITIAL_EVALUATION if k == 0 else k - 1).evaluation
    log = collect(domain.make_env("fixed", eval_seed), domain, AgentPolicy(agent, domain), 1)
    distance = np.linalg.norm(log.true_next[:, list(domain.position_index)] - domain.goal,
                              axis=1)
    return dict(true_return=float(episode_returns(log)[0]),
                final_distance=float(distance[-1]), closest_distance=float(distance.min()))


# -- the checkpoint: tensors, numbers and strings only ------------------------------------------

_BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones",
                  "timeouts")


def _suite_env(agent):
    """The suite's Gymnasium env inside the agent's VecEnv (and Monitor and wrappers)."""
    vec = agent.get_env()
    return getattr(vec, "venv", vec).envs[0].unwrapped


def _episode_start(agent):
    """The training env at an episode's start and every random stream the agent draws from,
    as weights-only-loadable values: what ``_continue_episode_start`` puts back so that the run
    goes on as the uninterrupted one would, to the bit. Taken between two rollouts (after the
    gradient step) when the last step ended an episode and the VecEnv has reset the env."""
    import random

    import torch

    suite, vec = _suite_env(agent), agent.get_env()
    physics = suite._env.physics
    numpy_state = np.random.get_state()
    task_state = suite.np_random.get_state()
    episode = dict(
        streams=json.dumps(dict(
            python=random.getstate(),
            numpy=[numpy_state[0], *map(_plain, numpy_state[2:])],
            task=[task_state[0], *map(_plain, task_state[2:])],
            action_space=agent.action_space.np_random.bit_generator.state,
            episode_num=int(agent._episode_num))),
        torch=torch.get_rng_state(),
        numpy_keys=torch.from_numpy(numpy_state[1].astype(np.int64)),
        task_keys=torch.from_numpy(task_state[1].astype(np.int64)),
        physics={name: torch.from_numpy(np.array(getattr(physics.data, name), np.float64))
                 for name in _PHYSICS_STATE + _PHYSICS_READINGS},
        last_obs=torch.from_numpy(np.array(agent._last_obs)))
    if hasattr(vec, "obs_rms"):
        episode["original_obs"] = torch.from_numpy(np.array(agent._last_original_obs))
        episode["returns"] = torch.from_numpy(np.array(vec.returns, np.float64))
    return episode


# The physics an episode's start is put back with: its state, then (after a forward, whose
# sensors draw from the noise stream) the sensor readings and the stream's position.
_PHYSICS_STATE = ("qpos", "qvel", "act", "time")
_PHYSICS_READINGS = ("sensordata", "plugin_state")


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def _continue_episode_start(agent, episode):
    """Puts ``_episode_start``'s values into a new agent of the same settings whose env has
    been reset once (the first reset SB3 would do), so that ``learn`` starts no new episode."""
    import random

    import torch

    streams = json.loads(episode["streams"])
    suite = _suite_env(agent)
    physics = suite._env.physics
    saved = episode["physics"]
    for name in _PHYSICS_STATE[:-1]:
        getattr(physics.data, name)[:] = saved[name].numpy()
    physics.data.time = float(saved["time"])
    with physics.model.disable("actuation"):  # as dm_control's after_reset
        physics.forward()  # the derived quantities of that state
    for name in _PHYSICS_READINGS:
        if name in saved:  # sensordata: not in the first such checkpoints
            getattr(physics.data, name)[:] = saved[name].numpy()
    version, internal, gauss = streams["python"]
    random.setstate((version, tuple(internal), gauss))
    name, *rest = streams["numpy"]
    np.random.set_state((name, episode["numpy_keys"].numpy().astype(np.uint32), *rest))
    name, *rest = streams["task"]
    suite.np_random.set_state((name, episode["task_keys"].numpy().astype(np.uint32), *rest))
    agent.action_space.np_random.bit_generator.state = streams["action_space"]
    torch.set_rng_state(episode["torch"])
    agent._episode_num = streams["episode_num"]
    agent._last_obs = episode["last_obs"].numpy().copy()
    agent._last_episode_starts = np.ones((1,), dtype=bool)
    vec = agent.get_env()
    if "original_obs" in episode:
        agent._last_original_obs = episode["original_obs"].numpy().copy()
        vec.returns = episode["returns"].numpy().copy()


def _state(agent, meta, at_episode_start=False):
    """What ``_restore`` needs, as a weights-only-loadable dict; `at_episode_start`: with
    ``_episode_start``'s values too (SAC between rollouts, after an episode's end)."""
    import torch

    state = dict(meta=json.dumps(meta), params=agent.get_parameters(),
                 num_timesteps=int(agent.num_timesteps), n_updates=int(agent._n_updates))
    for name in ("log_ent_coef", "ent_coef_tensor"):
        value = getattr(agent, name, None)
        if isinstance(value, torch.Tensor):
            state[name] = value.detach().clone()
    buffer = getattr(agent, "replay_buffer", None)
    if buffer is not None:
        size = buffer.buffer_size if buffer.full else buffer.pos
        state["buffer"] = {f: torch.from_numpy(np.ascontiguousarray(getattr(buffer, f)[:size]))
                           for f in _BUFFER_FIELDS if getattr(buffer, f, None) is not None}
        state["buffer_pos"], state["buffer_full"] = int(buffer.pos), bool(buffer.full)
    env = agent.get_env()
    if hasattr(env, "obs_rms"):
        state["normalize"] = {
            "obs_mean": torch.from_numpy(np.asarray(env.obs_rms.mean, np.float64)),
            "obs_var": torch.from_numpy(np.asarray(env.obs_rms.var, np.float64)),
            "obs_count": float(env.obs_rms.count),
            "ret_mean": torch.from_numpy(np.asarray(env.ret_rms.mean, np.float64)),
            "ret_var": torch.from_numpy(np.asarray(env.ret_rms.var, np.float64)),
            "ret_count": float(env.ret_rms.count)}
    if at_episode_start:
        state["episode"] = _episode_start(agent)
    return state


def _restore(agent, state):
    """Puts a checkpoint's state into a new agent of the same settings."""
    import torch

    agent.set_parameters(state["params"], exact_match=True, device="cpu")
    agent.num_timesteps = state["num_timesteps"]
    agent._n_updates = state["n_updates"]
    for name in ("log_ent_coef", "ent_coef_tensor"):
        if name in state:
            with torch.no_grad():
                getattr(agent, name).copy_(state[name])
    if "buffer" in state:
        buffer = agent.replay_buffer
        for field, value in state["buffer"].items():
            getattr(buffer, field)[:len(value)] = value.numpy()
        buffer.pos, buffer.full = state["buffer_pos"], state["buffer_full"]
    if "normalize" in state:
        env, n = agent.get_env(), state["normalize"]
        env.obs_rms.mean, env.obs_rms.var = n["obs_mean"].numpy(), n["obs_var"].numpy()
        env.obs_rms.count = n["obs_count"]
        env.ret_rms.mean, env.ret_rms.var = n["ret_mean"].numpy(), n["ret_var"].numpy()
        env.ret_rms.count = n["ret_count"]


def _save_checkpoint(folder, agent, meta, at_episode_start=False):
    import torch

    buffer = io.BytesIO()
    torch.save(_state(agent, meta, at_episode_start), buffer)
    files.write_atomic(folder / CHECKPOINT, lambda f: f.write(buffer.getvalue()), root=folder)


def _load_checkpoint(folder):
    import torch

    path = folder / CHECKPOINT
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
        meta = json.loads(state["meta"])
    except Exception as error:  # torch raises many kinds for a damaged or foreign file
        raise BaselineError(f"{path}: not a baseline checkpoint ({error})") from None
    return state, meta


# -- the run directory ----------------------------------------------------------------------


def read_config(folder):
    """The Settings of run directory `folder` (BaselineError naming the file)."""
    path = pathlib.Path(folder) / CONFIG
    try:
        config = files.read_json(path)
        version = config.get("version")
        if config.get("format") != FORMAT or version not in (VERSION, *CHANGED_SINCE):
            raise BaselineError(f"{path}: not a baseline run of format {FORMAT!r} version "
                                f"{VERSION} (or {', '.join(map(str, CHANGED_SINCE))})")
        settings = Settings(**config["settings"])
        if version != VERSION and (settings.agent, settings.setting) in CHANGED_SINCE[version]:
            raise BaselineError(
                f"{path}: a version-{version} run of {settings.agent} {settings.setting!r}, "
                f"which version {VERSION} trains differently (CHANGED_SINCE): remove its "
                "directory to train it again")
        return settings
    except files.FileFormatError as error:  # it names the file
        raise BaselineError(str(error)) from None
    except (OSError, KeyError, TypeError, ValueError) as error:
        if isinstance(error, BaselineError):
            raise
        raise BaselineError(f"{path}: {error}") from None


def read_metrics(folder):
    """metrics.csv of run `folder`: column -> float array (hetpg.runs.read_metrics's checks)."""
    try:
        return runs.read_metrics(folder)
    except runs.RunDirectoryError as error:
        raise BaselineError(str(error)) from None


def _config(settings):
    _, sb3, torch = _imports()
    return dict(format=FORMAT, version=VERSION, settings=dataclasses.asdict(settings),
                stable_baselines3=sb3.__version__, torch=torch.__version__)


def _write_metrics(folder, rows):
    files.write_csv(folder / METRICS, rows, root=folder)


def train(folder, settings, on_evaluation=None):
    """Trains (or resumes) the baseline run in `folder` to ``settings.episodes`` training
    episodes; the metrics rows. A folder with a run of the same settings to another budget is
    continued (a smaller budget: nothing to do). `on_evaluation(k, total)`: progress."""
    _imports()  # a clear ImportError before anything is written
    from stable_baselines3.common.callbacks import BaseCallback

    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = runs._Lock(folder)
    try:
        rows, state = [], None
        if (folder / CONFIG).is_file():
            written = read_config(folder)
            if not written.same_run(settings):
                differing = next(f.name for f in dataclasses.fields(settings)
                                 if getattr(written, f.name) != getattr(settings, f.name))
                raise BaselineError(
                    f"{folder / CONFIG}: {differing} is {getattr(written, differing)!r}, not "
                    f"{getattr(settings, differing)!r}: another run's directory")
            if (folder / CHECKPOINT).is_file():
                state, meta = _load_checkpoint(folder)
                rows = meta["rows"]
                if rows and rows[-1]["episodes"] == 0:
                    # stopped before its first trained episode: nothing is lost by starting
                    # again, and a new start with stream 0 is the uninterrupted run's twin
                    rows, state = [], None
        files.write_json(folder / CONFIG, _config(settings), root=folder)
        done = rows[-1]["episodes"] if rows else 0
        if done >= settings.episodes:
            _write_metrics(folder, rows)
            return rows
        # a checkpoint at an episode's start continues the run's own streams (the twin of the
        # uninterrupted run); an older or a PPO one, stopped mid-rollout, is reseeded
        exact = state is not None and "episode" in state
        agent = make_agent(settings, stream=len(rows) if state is not None and not exact else 0)
        if exact:
            agent._last_obs = agent.get_env().reset()  # before _restore: VecNormalize counts it
        if state is not None:
            _restore(agent, state)
        if exact:
            _continue_episode_start(agent, state["episode"])
        horizon = domains.get(settings.domain).horizon
        clock = dict(train=rows[-1]["train_seconds"] if rows else 0.0,
                     since=time.perf_counter(), saved=time.perf_counter())

        def record(k, episodes):
            clock["train"] += time.perf_counter() - clock["since"]
            row = dict(update=k, episodes=episodes, timesteps=int(agent.num_timesteps),
                       **evaluate(agent, settings.domain, settings.seed, k),
                       train_seconds=clock["train"])
            rows.append(row)
            _write_metrics(folder, rows)
            if on_evaluation is not None:
                on_evaluation(k, settings.evaluations)
            clock["since"] = time.perf_counter()

        def checkpoint(at_episode_start=False):
            _save_checkpoint(folder, agent, dict(rows=rows), at_episode_start)
            clock["saved"] = time.perf_counter()

        if not rows:
            record(0, 0)
            checkpoint()

        # SAC stores a step's transition after the callback's step and trains after the
        # rollout's end: its checkpoint waits for the next rollout's start after an episode's
        # end (then it holds the gradient step, the env has been reset, and the run continues
        # from it as it would have gone on), and its last step is left to learn's own stop,
        # whose final checkpoint is such a point too. PPO drops a partial rollout anyway: its
        # checkpoint is taken at once.
        off_policy = settings.agent == "sac"
        # every setting's SAC: one gradient step per env step, no state-dependent exploration
        # (whose noise is drawn before on_rollout_start, and not checkpointed)
        twin = (off_policy and agent.train_freq.frequency == 1 and not agent.use_sde
                and agent.train_freq.unit.value == "step")

        class Evaluations(BaseCallback):
            episodes, pending, at_episode_start = done, False, False

            def _on_step(self):
                ended = int(np.sum(self.locals["dones"]))
                self.at_episode_start = bool(ended)
                if not ended:
                    return True
                self.episodes += ended
                final = self.episodes >= settings.episodes
                if self.episodes % settings.eval_every == 0:
                    record(self.episodes // settings.eval_every, self.episodes)
                    if not final and time.perf_counter() - clock["saved"] > CHECKPOINT_SECONDS:
                        if off_policy:
                            self.pending = True
                        else:
                            checkpoint()
                return off_policy or not final

            def _on_rollout_start(self):
                if self.pending and (self.at_episode_start or not twin):
                    checkpoint(at_episode_start=twin)
                    self.pending = False

        remaining = (settings.episodes - done) * horizon
        callback = Evaluations()
        agent.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=False)
        # learn's end: after the last gradient step (SAC), the last step an episode's end
        checkpoint(at_episode_start=twin and callback.at_episode_start)
        if rows[-1]["episodes"] < settings.episodes:
            raise BaselineError(f"{folder}: training stopped at {rows[-1]['episodes']} "
                                f"episodes of {settings.episodes}")
        return rows
    finally:
        lock.close()
