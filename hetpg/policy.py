"""Deterministic policies with a flat parameter vector (paper Sec. 2.3, 3.3-3.5).

Every policy maps a model state ``s`` (the domain's observed state, ``hetpg.domains``) to an
action clipped to ``[low, high]``. Parameters are one flat vector (``params``, ``with_params``),
which is what the central-difference gradient (Alg. 3) perturbs. ``apply(params, states)``
evaluates many parameter vectors on many states at once — the batched rollouts call it once per
time step:

    params: (P, d), states: (P, K, n)  ->  actions: (P, K, m)

Policies:
  LinearPolicy      a = K (s[inputs] - goal[inputs])                (point robot; AUV u_f, u_v)
  TilePolicy        a = sum_i w_i^T phi_i(s), four tiles = the quadrants around the goal position;
                    phi_i(s) is the state error e = s[inputs] - goal[inputs] when s lies in tile
                    i and zero elsewhere (USV; AUV u_d)
  ComposedPolicy    one policy per action dimension, parameters concatenated (AUV)
"""

import numpy as np


def _as_bounds(low, high):
    low = np.atleast_1d(np.asarray(low, dtype=np.float64))
    high = np.atleast_1d(np.asarray(high, dtype=np.float64))
    if low.shape != high.shape or low.ndim != 1:
        raise ValueError(f"low/high: expected equal 1-D shapes, got {low.shape} and {high.shape}")
    if np.any(low > high):
        raise ValueError(f"low/high: expected low <= high, got {low} and {high}")
    return low, high


class Policy:
    """Base class: a parameter vector, bounds and a batched ``apply``."""

    def __init__(self, params, low, high):
        self.low, self.high = _as_bounds(low, high)
        params = np.asarray(params, dtype=np.float64).reshape(-1)
        if params.shape != (self.n_params,):
            raise ValueError(f"params: expected {self.n_params} values, got {params.size}")
        if not np.all(np.isfinite(params)):
            raise ValueError("params: expected finite values")
        self._params = params.copy()

    n_params = 0

    @property
    def n_actions(self):
        return self.low.size

    @property
    def params(self):
        """The flat parameter vector (a copy)."""
        return self._params.copy()

    def with_params(self, params):
        """The same policy with other parameters."""
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        Policy.__init__(clone, params, self.low, self.high)
        return clone

    def _raw(self, params, states):
        raise NotImplementedError

    def apply(self, params, states):
        """Actions (P, K, m) of parameter vectors `params` (P, d) at `states` (P, K, n)."""
        params = np.asarray(params, dtype=np.float64)
        states = np.asarray(states, dtype=np.float64)
        if params.ndim != 2 or params.shape[1] != self.n_params:
            raise ValueError(f"params: expected shape (P, {self.n_params}), got {params.shape}")
        if states.ndim != 3 or states.shape[0] != params.shape[0]:
            raise ValueError(f"states: expected shape ({params.shape[0]}, K, n), got {states.shape}")
        return np.clip(self._raw(params, states), self.low, self.high)

    def __call__(self, state):
        """The action (m,) at one state (n,)."""
        state = np.asarray(state, dtype=np.float64).reshape(1, 1, -1)
        return self.apply(self._params[None], state)[0, 0]

    def to_dict(self):
        """Everything needed to rebuild the policy (``policy_from_dict``)."""
        raise NotImplementedError


class LinearPolicy(Policy):
    """a = K (s[inputs] - goal[inputs]); parameters K (m, len(inputs)) in row-major order."""

    def __init__(self, goal, inputs, low, high, params=None):
        self.goal = np.asarray(goal, dtype=np.float64)
        self.inputs = np.asarray(inputs, dtype=np.int64)
        low, high = _as_bounds(low, high)
        self.n_params = low.size * self.inputs.size
        super().__init__(np.zeros(self.n_params) if params is None else params, low, high)

    def _raw(self, params, states):
        gains = params.reshape(params.shape[0], self.n_actions, self.inputs.size)
        error = states[..., self.inputs] - self.goal[self.inputs]
        return np.einsum("pmi,pki->pkm", gains, error)

    def to_dict(self):
        return dict(kind="linear", goal=self.goal.tolist(), inputs=self.inputs.tolist(),
                    low=self.low.tolist(), high=self.high.tolist(), params=self._params.tolist())


class TilePolicy(Policy):
    """a = sum_i w_i^T phi_i(s) over the four quadrants around the goal position.

    `position` holds the indices of (x, y) in the state; tile i is the quadrant
    (x >= x_goal) + 2 (y >= y_goal). Parameters: w (4, len(inputs)), row-major, one action.
    """

    N_TILES = 4

    def __init__(self, goal, position, inputs, low, high, params=None):
        self.goal = np.asarray(goal, dtype=np.float64)
        self.position = np.asarray(position, dtype=np.int64)
        self.inputs = np.asarray(inputs, dtype=np.int64)
        if self.position.shape != (2,):
            raise ValueError(f"position: expected the indices of x and y, got {position}")
        low, high = _as_bounds(low, high)
        if low.size != 1:
            raise ValueError("low/high: a TilePolicy has one action")
        self.n_params = self.N_TILES * self.inputs.size
        super().__init__(np.zeros(self.n_params) if params is None else params, low, high)

    def tile(self, states):
        """Tile index (...,) of each state (..., n)."""
        above = states[..., self.position] >= self.goal[self.position]
        return above[..., 0].astype(np.int64) + 2 * above[..., 1].astype(np.int64)

    def _raw(self, params, states):
        weights = params.reshape(params.shape[0], self.N_TILES, self.inputs.size)
        error = states[..., self.inputs] - self.goal[self.inputs]
        per_tile = np.einsum("pti,pki->pkt", weights, error)
        chosen = np.take_along_axis(per_tile, self.tile(states)[..., None], axis=-1)
        return chosen

    def to_dict(self):
        return dict(kind="tile", goal=self.goal.tolist(), position=self.position.tolist(),
                    inputs=self.inputs.tolist(), low=self.low.tolist(), high=self.high.tolist(),
                    params=self._params.tolist())


class ComposedPolicy(Policy):
    """Concatenates the actions of `parts` (each its own parameters, concatenated in order)."""

    def __init__(self, parts, params=None):
        self.parts = list(parts)
        self._sizes = [p.n_params for p in self.parts]
        self.n_params = sum(self._sizes)
        low = np.concatenate([p.low for p in self.parts])
        high = np.concatenate([p.high for p in self.parts])
        if params is None:
            params = np.concatenate([p.params for p in self.parts])
        super().__init__(params, low, high)

    def _split(self, params):
        return np.split(params, np.cumsum(self._sizes)[:-1], axis=-1)

    def _raw(self, params, states):
        return np.concatenate(
            [part._raw(p, states) for part, p in zip(self.parts, self._split(params))], axis=-1
        )

    def with_params(self, params):
        params = np.asarray(params, dtype=np.float64).reshape(-1)
        if params.size != self.n_params:
            raise ValueError(f"params: expected {self.n_params} values, got {params.size}")
        parts = [part.with_params(p) for part, p in zip(self.parts, self._split(params))]
        return ComposedPolicy(parts)

    def to_dict(self):
        return dict(kind="composed", parts=[p.to_dict() for p in self.parts])


def policy_from_dict(spec):
    """Rebuilds a policy from ``Policy.to_dict()``."""
    kind = spec.get("kind")
    if kind == "linear":
        return LinearPolicy(spec["goal"], spec["inputs"], spec["low"], spec["high"], spec["params"])
    if kind == "tile":
        # Policies saved while TilePolicy had an error scale hold "scale": all ones (no other
        # value was ever written by the learner).
        if np.any(np.asarray(spec.get("scale", 1.0), dtype=np.float64) != 1.0):
            raise ValueError(f"policy: a tile policy with error scale {spec['scale']} is not "
                             "supported (the scale was an experiment, dropped)")
        return TilePolicy(spec["goal"], spec["position"], spec["inputs"], spec["low"],
                          spec["high"], spec["params"])
    if kind == "composed":
        return ComposedPolicy([policy_from_dict(p) for p in spec["parts"]])
    raise ValueError(f"policy: unknown kind {kind!r}; expected 'linear', 'tile' or 'composed'")
