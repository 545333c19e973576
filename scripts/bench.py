"""Speed benchmarks, each against a reference measured in the same run.

    python scripts/bench.py                    # every section
    python scripts/bench.py --only gp predict  # some sections
    python scripts/bench.py --quick            # smaller sizes
    python scripts/bench.py --blas-threads 1   # pin BLAS threads (needs threadpoolctl)

Sections are functions ``bench_<name>(args)`` registered in ``SECTIONS``; each prints an aligned
table with the reference and the ratio. Timing goals live here, never in tests.
"""

import os
import sys

try:
    from hetpg import runtime
except ImportError:  # running from a checkout without installing: put the repo root on the path
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from hetpg import runtime

runtime.configure()  # before numpy and mujoco are imported: one BLAS thread, EGL

import argparse  # noqa: E402
import contextlib  # noqa: E402
import re  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from hetpg.gp import GP, ConvergenceWarning, HeteroscedasticGP  # noqa: E402


def _synthetic(rng, n, d=5, m=4):
    """Smooth outputs with input-dependent noise sd = 0.05 + 0.15 (x_1^2 + x_2^2): (n, d), (n, m)."""
    X = rng.uniform(-1.0, 1.0, (n, d))
    W = np.random.default_rng(123).standard_normal((d, m))
    F = np.sin(X @ W) + 0.5 * X[:, :m] ** 2
    sd = 0.05 + 0.15 * np.sum(X[:, :2] ** 2, axis=1, keepdims=True)
    return X, F + sd * rng.standard_normal((n, m))


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def _table(title, header, rows):
    print(f"\n== {title}")
    cells = [header] + [[c if isinstance(c, str) else f"{c:.4g}" for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for k, row in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(row, widths)))
        if k == 0:
            print("  ".join("-" * w for w in widths))


def _sklearn_gpr(d):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
    kernel = ConstantKernel(1.0) * RBF(np.ones(d)) + WhiteKernel(0.1)
    return GaussianProcessRegressor(kernel, alpha=1e-10, normalize_y=True, n_restarts_optimizer=0)


def bench_gp(args):
    """Standard GP fit: ours vs scikit-learn, d = 5, one output, no restarts."""
    rows = []
    for n in ([100, 200] if args.quick else [200, 800]):
        X, Y = _synthetic(np.random.default_rng(n), n, m=1)
        y = Y[:, 0]
        ours, t_ours = _timed(lambda: GP().fit(X, y))
        Xs = (X - X.mean(0)) / X.std(0)  # same standardised inputs for the reference
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sk, t_sk = _timed(lambda: _sklearn_gpr(X.shape[1]).fit(Xs, y))
        sk_lml = sk.log_marginal_likelihood_value_ - n * np.log(y.std())  # original units
        rows.append([str(n), t_ours, t_sk, t_sk / t_ours, ours.log_marginal_likelihood(), sk_lml,
                     ours.log_marginal_likelihood() - sk_lml])
    _table("GP fit (d=5, m=1, no restarts): goal speedup >= 3 at evidence no worse",
           ["n", "ours s", "sklearn s", "speedup", "ours lml", "sklearn lml", "lml diff"], rows)


def _lapack_unit(n, repeats=9):
    """Median seconds of one dpotrf + dpotrs + dpotri of an SPD n x n matrix, the core of one
    exact evidence-and-gradient evaluation: the unit fits are reported in ("u")."""
    from scipy.linalg import lapack

    rng = np.random.default_rng(0)
    A = rng.standard_normal((n, 6))
    K = np.exp(-0.5 * ((A[:, None, :] - A[None, :, :]) ** 2).sum(-1)) + 1e-2 * np.eye(n)
    y = rng.standard_normal(n)

    def unit():
        L, _ = lapack.dpotrf(K, lower=1, clean=1)
        lapack.dpotrs(L, y, lower=1)
        lapack.dpotri(L, lower=1)

    return float(np.median([_timed(unit)[1] for _ in range(repeats)]))


@contextlib.contextmanager
def _counting_evidence():
    """Counts hetpg.gp.evidence.EvidencePoint factorisations and gradients while active: yields a
    dict {"factorisations": int, "gradients": int} (value_and_grad counts too)."""
    from hetpg.gp import evidence

    counts = {"factorisations": 0, "gradients": 0}
    cls = evidence.EvidencePoint
    init, gradient = cls.__init__, cls.gradient

    def counted_init(point, *args, **kwargs):
        counts["factorisations"] += 1
        init(point, *args, **kwargs)

    def counted_gradient(point):
        if point._grad is None:
            counts["gradients"] += 1
        return gradient(point)

    cls.__init__, cls.gradient = counted_init, counted_gradient
    try:
        yield counts
    finally:
        cls.__init__, cls.gradient = init, gradient


def bench_hetgp(args):
    """HeteroscedasticGP, 4 outputs: cold fit, then warm refit on a new draw of the same size.

    Both searches (search="carried", the learner's, and "full", a full L-BFGS-B every
    maximisation, the reference) with h_optimize="first" (the learner's), and "full" with
    "every" (which cannot carry), with estimator="paper" (the learner's; the calibration
    section compares the estimators). Fits in LAPACK units (u, see _lapack_unit, measured in
    this run), with the EM iterations and the evidence gradients per output that explain them.
    """
    rows = []
    for n in ([100, 200] if args.quick else [200, 400, 800]):
        rng = np.random.default_rng(n)
        X, Y = _synthetic(rng, n)
        X2, Y2 = _synthetic(rng, n)
        unit = _lapack_unit(n)
        m = Y.shape[1]
        for mode in ("first", "every"):
            reference = None
            for search in ("full", "carried") if mode == "first" else ("full",):
                with warnings.catch_warnings(), _counting_evidence() as counts:
                    warnings.simplefilter("ignore", ConvergenceWarning)
                    cold, t_cold = _timed(lambda: HeteroscedasticGP(
                        seed=0, max_iter=args.het_max_iter, h_optimize=mode,
                        search=search, estimator="paper").fit(X, Y))
                    counts["gradients"] = 0
                    warm, t_warm = _timed(lambda: HeteroscedasticGP(
                        seed=1, max_iter=args.het_max_iter, h_optimize=mode,
                        search=search, estimator="paper").fit(X2, Y2, init=cold))
                lml = float(np.sum(warm.log_marginal_likelihood())) / n
                reference = reference or (t_cold, t_warm, lml)
                rows.append([str(n), mode, search, t_cold, t_cold / unit,
                             reference[0] / t_cold, t_warm, t_warm / unit,
                             reference[1] / t_warm, str(int(warm.n_iter_per_output_.sum())),
                             counts["gradients"] / m, str(warm.converged_), lml,
                             lml - reference[2]])
    _table(f"HeteroscedasticGP (d=5, m=4, tol=1e-4, max_iter={args.het_max_iter}): cold fit "
           "and warm refit; u = LAPACK units (dpotrf+dpotrs+dpotri of the same n, this run); "
           "speedup and lml/pt diff against search=full",
           ["n", "h_optimize", "search", "cold s", "cold u", "cold speedup", "warm s",
            "warm u", "warm speedup", "warm EM it (sum)", "warm grads/output", "converged",
            "warm lml/pt", "lml/pt diff"], rows)


def _nlpd(mean, var, y):
    """Mean negative log predictive density and the largest squared z of held-out y."""
    return (float(np.mean(0.5 * np.log(2 * np.pi * var) + 0.5 * (y - mean) ** 2 / var)),
            float(np.max((y - mean) ** 2 / var)))


def _calibration_data(args):
    """(name, splits) pairs; each split is (X, y, X_test, y_test): the motorcycle data (ten
    90/10 splits), Goldberg's problem (200 training, 1000 test points per seed) and the
    learner's usv and point transitions (a default run; fit on update k, score update k + 1,
    the USBL-noisy outputs x and y)."""
    import pathlib

    from hetpg.pg import Config, Trainer

    table = pathlib.Path(__file__).resolve().parents[1] / "tests" / "data" / "mcycle.csv"
    data = np.loadtxt(table, delimiter=",", comments="#", skiprows=4)
    X, y = data[:, :1], data[:, 1]
    count = 3 if args.quick else 10
    mcycle = []
    for seed in range(count):
        order = np.random.default_rng(seed).permutation(len(y))
        mcycle.append((X[order[13:]], y[order[13:]], X[order[:13]], y[order[:13]]))
    goldberg = []
    for seed in range(count):
        rng = np.random.default_rng(seed)
        draws = []
        for n in (200, 1000):
            x = rng.uniform(0.0, 1.0, n)
            draws += [x[:, None], 2.0 * np.sin(2.0 * np.pi * x) + (x + 0.5) * rng.standard_normal(n)]
        goldberg.append(tuple(draws))
    sets = [("mcycle", mcycle), ("goldberg", goldberg)]
    for domain in ("usv", "point"):
        trainer = Trainer(Config(domain=domain, updates=3 if args.quick else 5))
        logs = [trainer.step()[1] for _ in range(trainer.config.updates)]
        noisy = trainer.domain.position_index[:2]  # the USBL-measured outputs
        sets.append((f"{domain} x/y", [
            (a.inputs(), a.targets("delta")[:, j], b.inputs(), b.targets("delta")[:, j])
            for a, b in zip(logs, logs[1:]) for j in noisy]))
    return sets


def bench_calibration(args):
    """Held-out NLPD (lower is better) and fit time: HeteroscedasticGP (both estimators), the
    standard GP and, when installed, hetgpy (hetGP().mle(X, y), predictive variance sd2 +
    nugs), on the same splits; "max z^2": the worst held-out point's squared z."""
    models = {"GP": lambda: GP(),
              "HeteroscedasticGP(leverage)": lambda: HeteroscedasticGP(seed=0),
              "HeteroscedasticGP(paper)": lambda: HeteroscedasticGP(seed=0, estimator="paper")}
    try:
        from hetgpy import hetGP
    except ImportError:
        hetGP = None
        print("calibration: hetgpy is not installed (pip install hetgpy): its rows are skipped")
    rows = []
    for data, splits in _calibration_data(args):
        for name, make in list(models.items()) + ([("hetgpy", None)] if hetGP else []):
            scores, worst, seconds = [], [], []
            for X, y, X_test, y_test in splits:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    if make is None:
                        model = hetGP()
                        _, t = _timed(lambda: model.mle(X, y))
                        p = model.predict(X_test)
                        mean, var = p["mean"], p["sd2"] + p["nugs"]
                    else:
                        model, t = _timed(lambda: make().fit(X, y))
                        mean, var = model.predict(X_test)
                nlpd, z2 = _nlpd(mean, var, y_test)
                scores.append(nlpd)
                worst.append(z2)
                seconds.append(t)
            se = np.std(scores, ddof=1) / np.sqrt(len(scores))
            rows.append([data, name, str(len(splits)), float(np.mean(scores)), float(se),
                         max(worst), float(np.mean(seconds))])
    _table("calibration: held-out NLPD, mean and standard error over splits, and mean fit "
           "seconds", ["data", "model", "splits", "NLPD", "se", "max z^2", "fit s"], rows)


def bench_predict(args):
    """predict throughput at n training points, 4 outputs, vs scikit-learn predict per output."""
    n, k = (200, 2000) if args.quick else (800, 10000)
    rng = np.random.default_rng(0)
    X, Y = _synthetic(rng, n)
    Xq = rng.uniform(-1.0, 1.0, (k, X.shape[1]))
    gp = GP().fit(X, Y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        hgp = HeteroscedasticGP(seed=0, max_iter=5).fit(X, Y)
        sks = [_sklearn_gpr(X.shape[1]).set_params(optimizer=None).fit(X, Y[:, j])
               for j in range(Y.shape[1])]
    _, t_sk = _timed(lambda: [s.predict(Xq, return_std=True) for s in sks])
    rows = []
    for name, model in (("GP", gp), ("HeteroscedasticGP", hgp)):
        _, t = _timed(lambda: model.predict(Xq))
        rows.append([name, t, k / t, t_sk, t_sk / t])
    _table(f"predict (n={n}, m=4, {k} query points, mean + var)",
           ["model", "ours s", "points/s", "sklearn s", "speedup"], rows)


def _strip_usbl(xml):
    """The model text without the USBL sensor (the plugin-cost reference)."""
    from envs import _plugins

    xml = re.sub(r"<sensor>.*?</sensor>", "", xml, flags=re.S)
    return xml.replace(f'<plugin plugin="{_plugins.USBL_PLUGIN}"/>', "")


def _rate(fn, min_time):
    """Calls per second of fn(), over at least `min_time` seconds after one warm-up call."""
    fn()
    calls, start = 0, time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time:
            return calls / elapsed


def bench_suite(args):
    """Control steps per second through envs vs raw mj_step (same substeps); USBL plugin cost."""
    import mujoco

    import envs

    min_time = 0.5 if args.quick else 2.0
    rows = []
    for domain, task in envs.ALL_TASKS:
        env = envs.load(domain, task, task_kwargs={"random": 0})
        env.reset()
        spec = env.action_spec()
        action = (spec.minimum + spec.maximum) / 2
        n_sub = int(round(env.control_timestep() / env.physics.timestep()))

        def env_step():
            if env.step(action).last():
                env.reset()

        model, data = env.physics.model.ptr, env.physics.data.ptr
        xml, assets = getattr(envs, domain).get_model_and_assets()
        bare = mujoco.MjModel.from_xml_string(_strip_usbl(xml), assets)
        bare_data = mujoco.MjData(bare)
        env_rate = _rate(env_step, min_time)
        raw_rate = _rate(lambda: mujoco.mj_step(model, data, n_sub), min_time)
        bare_rate = _rate(lambda: mujoco.mj_step(bare, bare_data, n_sub), min_time)
        rows.append([domain, str(n_sub), env_rate, raw_rate, env_rate / raw_rate, bare_rate,
                     raw_rate / bare_rate])
    _table("suite: control steps/s through envs vs raw mj_step with the same substeps",
           ["domain", "substeps", "envs steps/s", "raw steps/s", "envs/raw",
            "raw without USBL", "with/without USBL"], rows)


def bench_rollout(args):
    """Batched model rollouts (hetpg.rollout) vs the per-rollout loop: goal speedup >= 10."""
    from hetpg import domains
    from hetpg.rollout import rollout_returns, rollout_returns_loop

    rows = []
    for name, mode, particles in (("point", "mean", 1), ("point", "sample", 10),
                                  ("usv", "mean", 1), ("auv", "mean", 1)):
        domain = domains.get(name)
        policy = domain.make_policy()
        rng = np.random.default_rng(0)
        n = 200
        states = domain.goal_state + 40 * rng.standard_normal((n, domain.n_state))
        actions = rng.uniform(policy.low, policy.high, (n, policy.n_actions))
        X = np.hstack([states, actions])
        Y = 0.1 * np.tanh(states / 50) + 0.05 * rng.standard_normal(states.shape)
        model = GP(optimizer=None).fit(X, Y)
        d = policy.n_params
        params = policy.params + 1e-3 * rng.standard_normal((2 * d, d))  # Alg. 3's batch
        horizon = 5 if args.quick else domain.horizon
        start = domain.start_state[None]
        kwargs = dict(mode=mode, particles=particles)
        _, t_batch = _timed(lambda: rollout_returns(
            model, policy, params, start, horizon, domain.reward,
            rng=np.random.default_rng(0), **kwargs))
        loop_params = params[:4]  # the loop is slow: time 4 vectors, scale to 2d
        _, t_loop = _timed(lambda: rollout_returns_loop(
            model, policy, loop_params, start, horizon, domain.reward,
            rng=np.random.default_rng(0), **kwargs))
        t_loop *= len(params) / len(loop_params)
        rows.append([name, f"{mode} x{particles}", str(2 * d), str(horizon), t_batch, t_loop,
                     t_loop / t_batch])
    _table("rollout: 2d perturbed policies, batched vs per-rollout loop (loop scaled from 4)",
           ["domain", "mode", "policies", "T", "batched s", "loop s", "speedup"], rows)


# The refit-speed issue's goals for a warm heteroscedastic fit, (domain, N) -> seconds on this
# machine (and LAPACK units where it gave them).
_FIT_GOALS = {("usv", 10): (0.5, None), ("usv", 20): (1.5, 70), ("auv", 5): (3.0, None),
              ("point", 20): (0.4, None)}


def bench_update(args):
    """One Alg. 2 update per domain, split into collection, model fit and gradient.

    The domain defaults with both models, and the refit goals' other N (het); the fit also in
    LAPACK units (u) with its EM iterations and evidence gradients per output, beside the goal.
    """
    from hetpg import domains
    from hetpg.pg import Config, Trainer

    cases = [(name, model, None) for name in ("point", "usv", "auv") for model in ("het", "gp")]
    if not args.quick:
        cases += [("point", "het", 20), ("usv", "het", 20)]
    rows = []
    for name, model, trajectories in cases:
        trainer = Trainer(Config(domain=name, model=model, updates=3, trajectories=trajectories))
        times = []
        for _ in range(1 if args.quick else 3):  # later updates are warm-started
            with _counting_evidence() as counts:
                row, _ = trainer.step()
            times.append([row["collect_time"], row["fit_time"], row["gradient_time"],
                          row["em_iterations"], counts["gradients"]])
        collect_s, fit_s, grad_s, em, grads = times[-1]
        total = collect_s + fit_s + grad_s
        n, m = int(row["n_train"]), len(trainer.domain.state_names)
        units = fit_s / _lapack_unit(n)
        goal_s, goal_u = _FIT_GOALS.get((name, trainer.config.trajectories), (None, None))
        goal = "" if model == "gp" or goal_s is None else (
            f"{goal_s:g} s" + ("" if goal_u is None else f", {goal_u} u"))
        rows.append([name, model, str(trainer.config.trajectories), str(n), collect_s, fit_s,
                     units, str(int(em)), grads / m, goal, grad_s, total,
                     total * domains.get(name).defaults.updates / 60.0])
    _table("update: one Alg. 2 update (the last of 3, warm-started), seconds; fit u = LAPACK "
           "units (dpotrf+dpotrs+dpotri of the same n); grads/output: evidence gradients per "
           "output (f and h); default run min = total x the domain's default U",
           ["domain", "model", "N", "points", "collect", "fit", "fit u", "EM it",
            "grads/output", "fit goal", "gradient", "total", "default run min"], rows)


def _fps(call, frames):
    start = time.perf_counter()
    for _ in range(frames):
        call()
    return frames / (time.perf_counter() - start)


def _interleaved(calls, frames, rounds):
    """Best-of-`rounds` fps of each zero-argument call, alternating so drift hits all alike."""
    best = [0.0] * len(calls)
    for _ in range(rounds):
        for i, call in enumerate(calls):
            best[i] = max(best[i], _fps(call, frames))
    return best


def _full_episode(domain_name, width, height):
    """A VideoRenderer and an Overlay holding a whole episode, at the episode's last state."""
    from hetpg import domains, render

    domain = domains.get(domain_name)
    env = domain.make_env("fixed", 0)
    renderer = render.VideoRenderer(env.physics, width, height)
    overlay = render.make_overlay(env.physics, height=height)
    for _ in render.episode_frames(env, domain, domain.make_policy(), _NoFrames(), overlay):
        pass
    return env, renderer, overlay


class _NoFrames:
    """A renderer stand-in for episode_frames: records the episode without drawing it."""

    def frame(self, overlay):
        return None


def bench_render(args):
    """Prints an aligned table: render case, fps ours, fps raw, ratio (goal >= 0.8)."""
    import mujoco

    from hetpg import domains, render

    width, height = 640, 480
    frames, rounds = (10, 2) if args.quick else (30, 3)
    domain_names = ("usv",) if args.quick else ("point", "usv", "auv")
    rows = []
    for name in domain_names:
        env, ours, overlay = _full_episode(name, width, height)
        raw = mujoco.Renderer(env.physics.model.ptr, height, width)
        data = env.physics.data.ptr

        def raw_frame():
            raw.update_scene(data, camera=render.DEFAULT_CAMERA)
            raw.render()

        fps_ours, fps_raw = _interleaved([lambda: ours.frame(overlay), raw_frame], frames, rounds)
        rows.append((f"frame {name} ({overlay.n_geoms} overlay geoms)", fps_ours, fps_raw))
        if name == "usv":
            steps = 10 if args.quick else 40
            with tempfile.TemporaryDirectory() as tmp:
                start = time.perf_counter()
                policy = domains.get(name).make_policy()
                result = render.render_video(name, policy, os.path.join(tmp, "v.mp4"),
                                             width=width, height=height, steps=steps,
                                             progress=False)
                fps_video = result.frames / (time.perf_counter() - start)
            rows.append((f"video {name} end to end (sim + mp4)", fps_video, fps_raw))
        ours.close()
        raw.close()

    _table(f"render {width}x{height}: hetpg.render vs raw mujoco.Renderer, goal ratio >= 0.8",
           ["case", "fps ours", "fps raw", "ratio"],
           [[case, ours_fps, raw_fps, ours_fps / raw_fps] for case, ours_fps, raw_fps in rows])
    return rows


class ProbeTask:
    """A sweep task (``hetpg.sweeps.Point``) for measuring a backend's per-run overhead: sleeps
    ``seconds`` and sends back ``size`` bytes (a 200-update run's small files are ~100 kB).
    Never finished, so every sweep runs it again. At module level, not in main: a pool's
    forkserver worker imports this script as ``__mp_main__`` to unpickle it (Ray ships it by
    value)."""

    FILE = "probe.bin"

    @staticmethod
    def check(settings):
        from hetpg import checks

        checks.non_negative_float("seconds", settings["seconds"])
        checks.non_negative_int("size", settings["size"])

    @staticmethod
    def cost(settings):
        return settings["seconds"]

    @classmethod
    def run(cls, point, folder, on_update=None):
        time.sleep(point.settings["seconds"])
        return {cls.FILE: os.urandom(point.settings["size"])}

    @staticmethod
    def finished(point, folder):
        return False

    @staticmethod
    def summary(folder):
        return "probe"


def bench_sweep(args):
    """hetpg-reproduce's sweeps on each backend (in-process, 2-worker pool, local Ray): the quick
    grid (``all --quick``, runs of about half a second) for wall time, and overhead probes of
    5 s (``ProbeTask``), for per-run overhead against run time.
    Overhead is submitted to written, less the run itself: serialisation, shipping the results
    and, in a worker's first run, the worker's start."""
    import statistics

    from hetpg import sweeps
    from hetpg.experiments import registry
    from hetpg.experiments.base import points_of

    grid = points_of([e for kind in registry.paper_kinds() for e in kind.build(quick=True)])
    # Paper-scale runs here: Fig. 3a model tests 0.14-691 s (median 0.3 s at N = 1), Fig. 2 runs
    # 32-1643 s. A probe sleeps 5 s and sends back a 200-update run's ~100 kB of small files.
    probe_seconds, probes = (1.0, 4) if args.quick else (5.0, 8)
    probe = [sweeps.Point("probe", f"p{i}", ProbeTask,
                          dict(seconds=probe_seconds, size=100_000)) for i in range(probes)]
    if args.quick:
        grid = grid[:8]
    backends = [("in-process", lambda: sweeps.make_backend(workers=1)),
                ("pool, 2 workers", lambda: sweeps.make_backend(workers=2))]
    try:
        import ray  # noqa: F401
        backends.append(("local Ray, 2 CPUs", lambda: sweeps.make_backend(workers=2, ray="local")))
    except ImportError:
        print("\n(sweep: Ray is not installed; pip install '.[cluster]' for its rows)")
    # The median run's overhead is the steady cost per run; the total adds the one-off costs (the
    # backend's start-up, each worker's start in its first run), which a paper-scale sweep's
    # long or many runs spread thin (sweep.json records them per session).
    columns = ["backend", "runs", "wall s", "start-up s", "median run s", "median overhead ms",
               "median overhead % of run", "all overhead incl. start-up, % of run time"]
    for title, points in (
            ("the quick reproduction grid (runs of ~0.5 s: a worker's start is a large share)",
             grid),
            (f"overhead probes of {probe_seconds:g} s sending 100 kB; goal overhead < 5 % of a "
             f"run", probe)):
        rows = []
        for name, make in backends:
            with tempfile.TemporaryDirectory() as tmp:
                backend = make()
                try:
                    report = sweeps.run_sweep(points, results=os.path.join(tmp, "results"),
                                              work=os.path.join(tmp, "runs"), backend=backend,
                                              progress=False)
                finally:
                    backend.close()
            run, over = report.run_seconds, report.overhead_seconds
            rows.append([name, str(len(run)), report.wall_seconds, report.startup_seconds,
                         statistics.median(run), 1000 * statistics.median(over),
                         100 * statistics.median(over) / statistics.median(run),
                         100 * (sum(over) + report.startup_seconds) / sum(run)])
        _table(f"sweep: {title}", columns, rows)


def bench_baselines(args):
    """Seconds per training episode: the model-based learner (one warm Alg. 2 update at the
    domain's N, divided by N) and stable-baselines3's SAC and PPO with their defaults
    (hetpg.baselines), against a raw episode of the same Gymnasium env under random actions.
    Issue 27's question "how much does the model save?" is in episodes; this is the other
    side, what each costs per episode on this machine."""
    from hetpg import baselines, domains
    from hetpg.pg import Config, Trainer

    try:
        baselines._imports()
        agents = baselines.AGENTS
    except ImportError as error:
        print(f"baselines: SAC and PPO left out: {error}")
        agents = ()
    rows = []
    for name in ("point", "usv"):
        horizon = domains.get(name).horizon
        env = baselines.make_env(name, seed=0)

        def raw_episode():
            env.reset()
            for _ in range(horizon):
                env.step(env.action_space.sample())
        raw = 1.0 / _rate(raw_episode, 0.5 if args.quick else 2.0)
        cases = []
        for model in ("het", "gp"):
            trainer = Trainer(Config(domain=name, model=model, updates=3))
            for _ in range(1 if args.quick else 2):  # the last one warm-started
                row, _ = trainer.step()
            cases.append((f"learner, {model}", (row["collect_time"] + row["fit_time"]
                                                 + row["gradient_time"])
                          / trainer.config.trajectories))
        episodes = 10 if args.quick else 40
        for agent_name in agents:
            agent = baselines.make_agent(baselines.Settings(domain=name, agent=agent_name))
            agent.learn(10 * horizon)  # past SAC's 100 random steps before learning
            t0 = time.perf_counter()
            # PPO trains once per 2048 steps: whole rollouts, so that its training counts
            steps = episodes * horizon if agent_name == "sac" else 2 * agent.n_steps
            agent.learn(steps, reset_num_timesteps=False)
            cases.append((f"{agent_name}, default", (time.perf_counter() - t0) * horizon / steps))
        for label, seconds in cases:
            rows.append([name, label, seconds, seconds / raw, raw])
    _table("baselines: seconds per training episode (learner: its 2nd update / N, early: a fit "
           "grows with the data kept; SAC, PPO: "
           "stable-baselines3 defaults, torch 1 thread) against a raw Gymnasium episode",
           ["domain", "method", "s/episode", "x raw episode", "raw episode s"], rows)


SECTIONS = {"gp": bench_gp, "hetgp": bench_hetgp, "calibration": bench_calibration,
            "predict": bench_predict,
            "suite": bench_suite, "rollout": bench_rollout, "update": bench_update,
            "render": bench_render, "sweep": bench_sweep, "baselines": bench_baselines}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=sorted(SECTIONS), metavar="NAME",
                        help=f"sections to run, of {sorted(SECTIONS)}")
    parser.add_argument("--quick", action="store_true", help="smaller sizes")
    parser.add_argument("--het-max-iter", type=int, default=1000,
                        help="EM iteration cap of the hetgp section (default 1000, Sec. 3.1)")
    parser.add_argument("--blas-threads", type=int, default=None,
                        help="limit BLAS threads (threadpoolctl); default: leave as is")
    args = parser.parse_args(argv)
    limit = contextlib.nullcontext()
    if args.blas_threads is not None:
        from threadpoolctl import threadpool_limits
        limit = threadpool_limits(args.blas_threads, user_api="blas")
    from hetpg.sweeps import machine  # the CPU model, as every sweep record names it
    print(f"machine: {machine()}")
    print(f"cores: {os.cpu_count()}, BLAS threads: "
          f"{args.blas_threads if args.blas_threads is not None else 'default'}")
    with limit:
        for name in args.only or SECTIONS:
            SECTIONS[name](args)


if __name__ == "__main__":
    main()
