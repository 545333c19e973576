"""Transition logs from the true environment and model training sets.

A :class:`Transitions` log holds, for every control step of every trajectory (rows in time order,
trajectory after trajectory):

    states       (n_rows, n)   observed model state s_t (hetpg.domains: USBL position + proprioception)
    actions      (n_rows, m)   a_t
    next_states  (n_rows, n)   observed s_{t+1}
    true_states  (n_rows, n)   the true s_t in the same coordinates (evaluation only)
    true_next    (n_rows, n)   the true s_{t+1}
    rewards      (n_rows,)     the environment's reward for the step
    episode      (n_rows,)     trajectory index

Model inputs are (s_t, a_t). Targets are, by default, state differences s_{t+1} - s_t (Deisenroth
and Rasmussen's choice: the GP prior of zero mean then means "the state does not change", which
extrapolates far better than "the state is zero"); ``target="absolute"`` gives s_{t+1}, which is
what Sec. 2.1 literally says.
"""

import dataclasses

import numpy as np

from hetpg import checks
from hetpg.files import FileFormatError, NpzArchive, write_atomic

TARGETS = ("delta", "absolute")
# The arrays of a Transitions log, in the order of its fields (and of its .npz files).
FIELDS = ("states", "actions", "next_states", "true_states", "true_next", "rewards", "episode")
# The bounds of a log read without its run's config (5 arrays of 10^6 rows and 20 values: 0.8 GB)
MAX_ROWS = 10**6
MAX_WIDTH = 1000


@dataclasses.dataclass
class Transitions:
    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    true_states: np.ndarray
    true_next: np.ndarray
    rewards: np.ndarray
    episode: np.ndarray

    def __len__(self):
        return len(self.states)

    @property
    def n_episodes(self):
        return int(np.unique(self.episode).size)

    def inputs(self):
        """Model inputs X = [s_t, a_t]: (n_rows, n + m)."""
        return np.hstack([self.states, self.actions])

    def targets(self, target="delta"):
        """Model targets Y: s_{t+1} - s_t ("delta") or s_{t+1} ("absolute"), (n_rows, n)."""
        check_target(target)
        return self.next_states - self.states if target == "delta" else self.next_states.copy()

    def concatenate(self, other):
        """This log followed by `other` (episode indices of `other` shifted after ours)."""
        if len(self) == 0:
            return other
        offset = self.episode.max() + 1
        merged = {f: np.concatenate([getattr(self, f), getattr(other, f)]) for f in FIELDS}
        merged["episode"] = np.concatenate([self.episode, other.episode + offset])
        return Transitions(**merged)

    def save(self, path, root=None):
        """Writes the log to `path` (.npz) atomically (root: as for hetpg.files.write_atomic)."""
        write_atomic(path, lambda f: np.savez(f, **{k: getattr(self, k) for k in FIELDS}),
                     root=root)

    @classmethod
    def load(cls, path, n_state=None, n_action=None, max_rows=MAX_ROWS):
        """The log in `path` (.npz): exactly the FIELDS, float64 (rows, n_state), (rows,
        n_action), (rows,) and int64 ``episode`` (rows,), rows <= `max_rows`; n_state,
        n_action None: any width. Every member's dtype and shape are checked from its header
        before any data is read; hetpg.files.FileFormatError naming the file otherwise."""
        rows = range(0, max_rows + 1)
        state = range(1, MAX_WIDTH + 1) if n_state is None else n_state
        action = range(1, MAX_WIDTH + 1) if n_action is None else n_action
        with NpzArchive(path) as archive:
            if set(archive.headers) != set(FIELDS):
                raise FileFormatError(f"{path}: members {sorted(archive.headers)}, expected "
                                      f"{sorted(FIELDS)}")
            n, state = archive.check("states", "f", (rows, state))
            action = archive.check("actions", "f", (n, action))[1]
            for field in ("next_states", "true_states", "true_next"):
                archive.check(field, "f", (n, state))
            archive.check("rewards", "f", (n,))
            archive.check("episode", "i", (n,))
            return cls(**{f: archive.read(f) for f in FIELDS})

    @classmethod
    def empty(cls, n_state, n_action):
        z = np.zeros((0, n_state))
        return cls(z, np.zeros((0, n_action)), z.copy(), z.copy(), z.copy(), np.zeros(0),
                   np.zeros(0, dtype=np.int64))


def check_target(target):
    return checks.choice("target", target, TARGETS)


def next_state_from_target(states, prediction, target):
    """Inverse of ``Transitions.targets``: the predicted next state."""
    return states + prediction if target == "delta" else prediction


def episode(env, domain, policy, explore=0.0, rng=None, steps=None):
    """The one episode loop: yields ``(timestep, action)`` for one episode of `policy` in `env`.

    First the reset (action None), then one pair per control step, the action being the one
    applied. The policy acts on the observed model state, ``policy(domain.observe(obs))``, as on
    the robot; the start is the task's (fixed or uniform, from the task's seeded ``random``).
    `steps` caps the control steps (None: until the environment's time limit).

    explore: sd of Gaussian noise added to every action, as a fraction of the action's
    half-range (``policy.high - policy.low`` over 2), clipped to the bounds; `rng` (a
    ``numpy.random.Generator``) draws it. Why: a deterministic linear policy makes the action an
    exact linear function of the model inputs, so a model fitted to its data cannot tell the
    action's effect from the state's.
    """
    explore = checks.non_negative_float("explore", explore)
    if explore > 0 and rng is None:
        raise ValueError("rng: exploration noise needs a numpy.random.Generator")
    if steps is not None:
        steps = checks.positive_int("steps", steps)
    half_range = (policy.high - policy.low) / 2.0
    timestep = env.reset()
    yield timestep, None
    step = 0
    while not timestep.last() and (steps is None or step < steps):
        action = policy(domain.observe(timestep.observation))
        if explore > 0:
            action = np.clip(action + explore * half_range * rng.standard_normal(action.shape),
                             policy.low, policy.high)
        timestep = env.step(action)
        yield timestep, action
        step += 1


def collect(env, domain, policy, n_trajectories, explore=0.0, rng=None):
    """Runs `n_trajectories` episodes of `policy` in the dm_env `env`; returns their Transitions.

    explore, rng: as for :func:`episode`.
    """
    rows = {f: [] for f in FIELDS}
    for index in range(n_trajectories):
        state = true_state = None
        for timestep, action in episode(env, domain, policy, explore, rng):
            next_state = domain.observe(timestep.observation)
            true_next = domain.true_state(env.physics.state())
            if action is not None:
                for field, value in zip(FIELDS, (state, action, next_state, true_state,
                                                  true_next, timestep.reward, index)):
                    rows[field].append(value)
            state, true_state = next_state, true_next
    arrays = {f: np.asarray(v, dtype=np.float64) for f, v in rows.items()}
    arrays["episode"] = arrays["episode"].astype(np.int64)
    return Transitions(**arrays)
