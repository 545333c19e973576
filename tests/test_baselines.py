"""Model-free baselines (hetpg.baselines, hetpg.experiments.baselines): what the agents see and
do, the learner's evaluation seeds, real SAC and PPO training, resume, a safe checkpoint, and the
success rules of the tables on hand-made curves."""

import dataclasses
import math
import pathlib
import shutil
import warnings

import numpy as np
import pytest

from hetpg import baselines, checks, domains, files
from hetpg.commands import reproduce
from hetpg.experiments import registry
from hetpg.experiments.baselines import _episodes_to_majority, _judge, budgets
from hetpg.pg import Config, Trainer, update_seeds

torch = pytest.importorskip("torch", reason="the baselines extra is not installed")
pytest.importorskip("stable_baselines3", reason="the baselines extra is not installed")
pytest.importorskip("shimmy", reason="the gym extra is not installed")


@pytest.mark.parametrize("kwargs, name", [
    (dict(agent="dqn"), "agent"), (dict(setting="tuned"), "setting"),
    (dict(domain="boat"), "domain"), (dict(episodes=0), "episodes"),
    (dict(episodes=25), "episodes"), (dict(seed=-1), "seed"), (dict(eval_every=0), "eval_every")])
def test_settings_refuse_bad_values_by_name(kwargs, name):
    with pytest.raises(checks.SettingError) as error:
        baselines.Settings(**kwargs)
    assert error.value.name == name


@pytest.mark.parametrize("domain_name", ["point", "usv"])
def test_the_agent_sees_the_learners_policy_input_and_acts_in_minus_one_to_one(domain_name):
    domain = domains.get(domain_name)
    env = baselines.make_env(domain_name)
    observation, _ = env.reset(seed=3)
    suite = env.unwrapped._env  # the dm_control environment under shimmy
    state = domain.observe(suite._task.get_observation(suite.physics))
    np.testing.assert_allclose(observation, (state - domain.goal_state).astype(np.float32))
    assert env.observation_space.shape == (domain.n_state,)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    # +1 is the top of the task's action range, -1 its bottom
    spec = domain.make_env().action_spec()
    low, high = baselines._action_bounds(domain_name)
    np.testing.assert_array_equal(low, spec.minimum)
    np.testing.assert_array_equal(high, spec.maximum)


def test_far_field_observations_are_clipped():
    domain = domains.get("point")
    far = np.array([1e12, 0.0, -1e30, 5.0])
    x = baselines.observed_input(domain, far + domain.goal_state)
    np.testing.assert_array_equal(x, [baselines.OBSERVATION_LIMIT, 0.0,
                                      -baselines.OBSERVATION_LIMIT, 5.0])


class _Constant:
    """An agent stub whose deterministic action is a constant in [-1, 1]."""

    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, observation, deterministic=False):
        assert deterministic
        return self.action, None

    def get_env(self):
        return None


@pytest.mark.parametrize("k", [0, 1, 7])
def test_evaluation_k_is_the_learners_evaluation_after_k_updates(k):
    """The same episode as the learner's evaluation (same seed, same loop) of the same
    policy: a constant action, here 0.5 of the way from the middle to the top."""
    result = baselines.evaluate(_Constant([0.5, -0.25]), "point", seed=4, k=k)
    trainer = Trainer(Config(domain="point", seed=4))

    class Fixed:
        low, high = np.array([-10.0, -10.0]), np.array([10.0, 10.0])

        def __call__(self, state):
            return np.array([5.0, -2.5])

    seed = (update_seeds(4, 2**32 - 1) if k == 0 else update_seeds(4, k - 1)).evaluation
    true_return, log = trainer.evaluate(Fixed(), seed)
    final, closest = trainer.goal_distances(log)
    assert result == pytest.approx(dict(true_return=true_return, final_distance=final,
                                        closest_distance=closest), rel=1e-12)


@pytest.mark.parametrize("agent", baselines.AGENTS)
def test_a_few_hundred_steps_of_each_agent_then_a_resume_to_a_larger_budget(tmp_path, agent):
    folder = tmp_path / agent
    settings = baselines.Settings(domain="point", agent=agent, seed=1, episodes=20)
    rows = baselines.train(folder, settings)
    horizon = domains.get("point").horizon
    assert [r["update"] for r in rows] == [0, 1, 2]
    assert tuple(baselines.read_metrics(folder)) == baselines.METRIC_COLUMNS
    assert [r["episodes"] for r in rows] == [0, 10, 20]
    assert [r["timesteps"] for r in rows] == [0, 10 * horizon, 20 * horizon]
    assert all(math.isfinite(r["true_return"]) and r["true_return"] < 0 for r in rows)
    metrics = baselines.read_metrics(folder)
    np.testing.assert_array_equal(metrics["episodes"], [0, 10, 20])
    assert baselines.read_config(folder) == settings
    # the checkpoint holds tensors and plain values only
    state = torch.load(folder / baselines.CHECKPOINT, weights_only=True)
    assert state["num_timesteps"] == 20 * horizon
    if agent == "sac":
        assert state["buffer"]["observations"].shape[0] == 20 * horizon
    # the same call again does nothing; a larger budget continues the run
    assert baselines.train(folder, settings) == rows
    more = baselines.train(folder, baselines.Settings(domain="point", agent=agent, seed=1,
                                                      episodes=30))
    assert more[:3] == rows
    assert more[3]["episodes"] == 30 and more[3]["timesteps"] == 30 * horizon
    assert more[3]["train_seconds"] >= rows[2]["train_seconds"]


def test_a_normalized_runs_statistics_are_its_observations_and_survive_a_resume(tmp_path):
    """The "normalized" setting: SB3's VecNormalize, whose running statistics are checkpointed,
    restored on a resume, and applied to the evaluation episodes' inputs."""
    settings = baselines.Settings(domain="point", agent="sac", setting="normalized", seed=3,
                                  episodes=20)
    baselines.train(tmp_path, settings)
    horizon = domains.get("point").horizon
    state = torch.load(tmp_path / baselines.CHECKPOINT, weights_only=True)
    norm = state["normalize"]
    # the statistics saw the first reset and every step's observation (the buffer holds the
    # raw observation before each step: all of them but the last step's); count starts at 1e-4
    steps = 20 * horizon
    assert norm["obs_count"] == pytest.approx(steps + 1 + 1e-4, abs=1e-9)
    seen = state["buffer"]["observations"].numpy().reshape(steps, -1).astype(np.float64)
    # one observation of the 401 is not in the buffer: it moves the mean by at most its
    # distance from the mean / 401, and the observations are within +-OBSERVATION_LIMIT
    np.testing.assert_allclose(norm["obs_mean"].numpy(), seen.mean(axis=0),
                               atol=2 * baselines.OBSERVATION_LIMIT / steps)
    assert np.all(norm["ret_var"].numpy() > 1.0)  # -0.1 d^2 a step: a return far from unit
    # a resume continues the statistics as the uninterrupted run does (a fresh VecNormalize
    # would count 10 episodes and one reset; one that kept the resume's own reset, one more)
    baselines.train(tmp_path, dataclasses.replace(settings, episodes=30))
    more = torch.load(tmp_path / baselines.CHECKPOINT, weights_only=True)["normalize"]
    assert more["obs_count"] == pytest.approx(30 * horizon + 1 + 1e-4, abs=1e-9)
    # the evaluation's policy acts on the normalised input
    agent = baselines.make_agent(settings)
    baselines._restore(agent, torch.load(tmp_path / baselines.CHECKPOINT, weights_only=True))
    domain = domains.get("point")
    policy = baselines.AgentPolicy(agent, domain)
    state_x = domain.goal_state + np.array([40.0, -30.0, 1.0, 2.0])
    x = baselines.observed_input(domain, state_x)
    normalised, _ = agent.predict(agent.get_env().normalize_obs(x), deterministic=True)
    raw, _ = agent.predict(x, deterministic=True)
    low, high = policy.low, policy.high
    np.testing.assert_allclose(policy(state_x), low + (normalised + 1) * (high - low) / 2)
    assert not np.allclose(normalised, raw)


def test_an_interrupted_run_resumes_from_its_last_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setattr(baselines, "CHECKPOINT_SECONDS", 0.0)  # a checkpoint per evaluation
    settings = baselines.Settings(domain="point", agent="ppo", seed=2, episodes=40)

    def stop(k, total):
        if k == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        baselines.train(tmp_path, settings, on_evaluation=stop)
    assert len(baselines.read_metrics(tmp_path)["update"]) == 3
    rows = baselines.train(tmp_path, settings)
    assert [r["episodes"] for r in rows] == [0, 10, 20, 30, 40]


@pytest.mark.parametrize("domain_name, setting", [("point", "normalized"), ("usv", "default")])
def test_a_sac_run_stopped_or_continued_is_the_uninterrupted_runs_twin(
        tmp_path, monkeypatch, domain_name, setting):
    """SAC's checkpoints are taken at an episode's start with every random stream (torch,
    numpy's global one of the replay buffer, the task's, the USBL plugin's counter, the action
    space's) and the env's state: a run killed after one and resumed, or a finished run
    continued to a larger budget, is the uninterrupted run to the bit (the oracle). Leaving out
    any one of the torch, numpy, task or plugin streams changes the continuation (checked by
    mutation on the point robot, 2026-12-25)."""
    monkeypatch.setattr(baselines, "CHECKPOINT_SECONDS", 0.0)  # a checkpoint per evaluation
    settings = baselines.Settings(domain=domain_name, agent="sac", setting=setting, seed=5,
                                  episodes=20)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "train_seconds"} for r in rows]
    whole = strip(baselines.train(tmp_path / "whole", settings))
    assert len({r["true_return"] for r in whole}) == 3  # it learns something: rows differ

    def stop(k, total):
        if k == 2:
            raise KeyboardInterrupt  # a kill after the checkpoint of 10 episodes
    with pytest.raises(KeyboardInterrupt):
        baselines.train(tmp_path / "killed", settings, on_evaluation=stop)
    state = torch.load(tmp_path / "killed" / baselines.CHECKPOINT, weights_only=True)
    assert state["num_timesteps"] == 10 * domains.get(domain_name).horizon
    assert "episode" in state
    if domain_name == "point":  # a checkpoint of before 2026-12-25, without the streams
        shutil.copytree(tmp_path / "killed", tmp_path / "older")
        del state["episode"]
        torch.save(state, tmp_path / "older" / baselines.CHECKPOINT)
        older = strip(baselines.train(tmp_path / "older", settings))
        assert older[:2] == whole[:2] and older[2] != whole[2]  # resumed, reseeded
    assert strip(baselines.train(tmp_path / "killed", settings)) == whole
    baselines.train(tmp_path / "continued", dataclasses.replace(settings, episodes=10))
    assert strip(baselines.train(tmp_path / "continued", settings)) == whole
    # and what the last step did, which no evaluation sees: the final checkpoints are equal
    # (networks, optimisers, buffer, entropy coefficient, statistics, streams; not the rows)
    final = [torch.load(tmp_path / name / baselines.CHECKPOINT, weights_only=True)
             for name in ("whole", "killed", "continued")]
    for state in final:
        del state["meta"]
    assert "episode" in final[0]
    _assert_same(final[0], final[1])
    _assert_same(final[0], final[2])


def _assert_same(a, b, path="state"):
    """Nested dicts, lists and tensors equal to the bit."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), path
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for key in a:
            _assert_same(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{path}[{i}]")
    else:
        assert a == b, path


def test_another_runs_directory_and_a_foreign_checkpoint_are_refused(tmp_path):
    baselines.train(tmp_path, baselines.Settings(agent="ppo", seed=0, episodes=10))
    with pytest.raises(baselines.BaselineError, match="seed is 0, not 1"):
        baselines.train(tmp_path, baselines.Settings(agent="ppo", seed=1, episodes=10))

    # a pickle that would run code when loaded without weights_only
    class Payload:
        def __reduce__(self):
            return (pathlib.Path(tmp_path / "ran").touch, ())

    torch.save({"meta": "{}", "x": Payload()}, tmp_path / baselines.CHECKPOINT)
    with pytest.raises(baselines.BaselineError, match="not a baseline checkpoint"):
        baselines.train(tmp_path, baselines.Settings(agent="ppo", seed=0, episodes=20))
    assert not (tmp_path / "ran").exists()


def test_vecnormalize_discounts_as_the_agent_and_older_runs_of_a_changed_setting_are_refused(
        tmp_path):
    # rl-baselines3-zoo's ExperimentManager: "Use the same discount factor as for the
    # algorithm" (normalize_kwargs["gamma"] = hyperparams["gamma"]); the zoo's PPO entry: 0.9
    for agent, setting, gamma in [("ppo", "zoo", 0.9), ("ppo", "normalized", 0.99),
                                  ("sac", "normalized", 0.99)]:
        made = baselines.make_agent(baselines.Settings(agent=agent, setting=setting))
        assert made.gamma == made.get_env().gamma == gamma
    assert baselines.ZOO["ppo"]["kwargs"]["gamma"] == 0.9
    # a version-1 run reads unless its setting trained differently before version 2
    def write(folder, version, settings):
        folder.mkdir(exist_ok=True)
        files.write_json(folder / baselines.CONFIG, dict(
            format=baselines.FORMAT, version=version, settings=dataclasses.asdict(settings)),
            root=folder)

    sac_zoo = baselines.Settings(agent="sac", setting="zoo", episodes=10)
    write(tmp_path / "sac-zoo", 1, sac_zoo)
    assert baselines.read_config(tmp_path / "sac-zoo") == sac_zoo
    write(tmp_path / "ppo-zoo", 1, baselines.Settings(agent="ppo", setting="zoo", episodes=10))
    with pytest.raises(baselines.BaselineError, match=(
            f"{baselines.CONFIG}: a version-1 run of ppo 'zoo', which version 2 "
            "trains differently .*remove its directory")):
        baselines.read_config(tmp_path / "ppo-zoo")
    for version in (0, [1]):
        write(tmp_path / "sac-zoo", version, sac_zoo)
        with pytest.raises(baselines.BaselineError, match="not a baseline run of format"):
            baselines.read_config(tmp_path / "sac-zoo")


def _trial(distances, returns=None):
    distances = np.asarray(distances, dtype=np.float64)
    k = len(distances)
    return dict(run="r", episodes=np.arange(k) * 10.0, distance=distances,
                true_return=np.full(k, -2000.0) if returns is None else returns,
                seconds=np.arange(k, dtype=np.float64))


def test_the_tables_success_rules_and_episodes_to_most_seeds():
    # trial i is 50 m off until evaluation 10 i and 1 m off from evaluation 10 i + 1 on (61
    # evaluations: 600 training episodes). Rule (a) at evaluation k reads evaluations
    # k - 19..k; numpy's median of 20 is the mean of the 10th and 11th smallest, so it is
    # within 10 m once 11 of the 20 are.
    trials = [_trial([50.0] * (10 * i + 1) + [1.0] * (60 - 10 * i)) for i in range(5)]
    judged = [_judge(t, 600, reference=-1760.0) for t in trials]
    assert [j["a"] for j in judged] == [True] * 5  # evaluations 41..60: all within
    assert [j["b"] for j in judged] == [True] * 5
    assert all(j["c"] is False for j in judged)  # -2000 < -1760 - 0.05 * 1760
    # at 300 episodes (k = 30, evaluations 11..30): trials 0 and 1 have all 20 within,
    # trial 2 only 21..30, 10 of 20 (median (1 + 50) / 2)
    assert [_judge(t, 300, reference=None)["a"] for t in trials] == [True, True] + [False] * 3
    # a majority (3 of 5) needs trial 2: 11 within means k - 20 >= 11, k = 31
    assert _episodes_to_majority(trials, 600) == 310.0
    assert math.isnan(_episodes_to_majority(trials, 300))


def test_the_ratio_column_is_the_episodes_to_most_seeds_over_the_learners(monkeypatch):
    """"How much the model saves": a method's episodes until rule (a) holds in most trials over
    the heteroscedastic learner's at 2000 episodes. With trial i within 10 m from evaluation
    w_i + 1 on, rule (a) first holds at evaluation w_i + 11 (11 of the last 20 within), and 3 of
    5 trials need the third: het w = 20 -> 310 episodes, sac w = 60 -> 710."""
    het = [_trial([50.0] * (10 * i + 1) + [1.0] * (200 - 10 * i)) for i in range(5)]
    sac = [_trial([50.0] * (30 * i + 1) + [1.0] * (200 - 30 * i)) for i in range(5)]
    (experiment,) = registry.BASELINES.build("point")
    kind = type(registry.BASELINES)
    monkeypatch.setattr(kind, "curves", lambda self, e, r: {"het": het, "sac-normalized": sac})
    rows = {r["method"]: r for r in registry.BASELINES.tables(experiment, "unused")[""]}
    assert set(rows) == {"het", "sac-normalized"}  # neither reaches 20000: one row each
    assert rows["het"]["episodes_to_majority"] == 310.0
    assert rows["het"]["episodes_to_majority_ratio"] == 1.0
    assert rows["sac-normalized"]["episodes_to_majority"] == 710.0
    assert rows["sac-normalized"]["episodes_to_majority_ratio"] == pytest.approx(710 / 310)
    # no learner runs (a quick sweep's folders): no ratio
    monkeypatch.setattr(kind, "curves", lambda self, e, r: {"sac-normalized": sac})
    (row,) = registry.BASELINES.tables(experiment, "unused")[""]
    assert row["episodes_to_majority"] == 710.0 and math.isnan(row["episodes_to_majority_ratio"])


def test_budgets_and_the_reproduce_options(capsys):
    (experiment,) = registry.BASELINES.build("point")
    assert budgets(experiment) == (2000, 20000)
    assert len(experiment.points) == 2 * len(baselines.SETTINGS) * 10
    (normalized,) = registry.BASELINES.build("point", agents=["sac"], settings=["normalized"],
                                             trials=2)
    assert [p.name for p in normalized.points] == ["point-sac-normalized-s0",
                                                   "point-sac-normalized-s1"]
    assert {p.settings["episodes"] for p in experiment.points} == {20000}
    (ppo,) = registry.BASELINES.build("usv", agents=["ppo"], episodes=2000, trials=3)
    # the budgets do not follow --episodes: a sweep to 2000 writes the grid's tables
    assert budgets(ppo) == (2000, 20000)
    assert budgets(registry.BASELINES.build("usv", episodes=500)[0]) == (500, 2000, 20000)
    assert [p.name for p in ppo.points][:4] == ["usv-ppo-default-s0", "usv-ppo-default-s1",
                                               "usv-ppo-default-s2", "usv-ppo-zoo-s0"]
    assert registry.BASELINES not in registry.paper_kinds()
    for argv, message in [(["baselines", "--models", "het"], "argument --models"),
                          (["baselines", "--updates", "5"], "argument --updates"),
                          (["baselines", "--episodes", "25"], "argument --episodes: expected "
                           "a multiple of eval_every (10)"),
                          (["baselines", "--agents", "dqn"], "invalid choice: 'dqn'"),
                          (["baselines", "--settings", "tuned"], "invalid choice: 'tuned'")]:
        with pytest.raises(SystemExit):
            reproduce.main([*argv, "--aggregate-only"])
        assert message in capsys.readouterr().err


def test_the_command_trains_reports_and_refuses_bad_input_by_option(tmp_path, capsys):
    from hetpg.commands import baseline

    out = tmp_path / "run"
    assert baseline.main(["--out", str(out), "--agent", "ppo", "--episodes", "10"]) == 0
    assert "after 10 training episodes" in capsys.readouterr().out
    assert baselines.read_config(out).episodes == 10
    for argv, message in [(["--episodes", "15"], "argument --episodes: expected a multiple of "
                           "eval_every (10), got 15"),
                          (["--seed", "-2"], "argument --seed: expected an integer >= 0"),
                          (["--agent", "ppo", "--seed", "3", "--episodes", "20"],
                           "seed is 0, not 3")]:
        with pytest.raises(SystemExit):
            baseline.main(["--out", str(out), *argv])
        assert message in capsys.readouterr().err


def test_rolling_success_is_rule_a_after_each_evaluation():
    from hetpg.plot import rolling_success

    distance = [99.0, 50.0, 1.0, 1.0, 50.0, 50.0, 50.0]
    # k = 1: [50]; 2: [50, 1] median 25.5; 3: [50, 1, 1] -> 1; with window 3: k = 4 [1, 1, 50]
    # -> 1, k = 5 [1, 50, 50] -> 50
    np.testing.assert_array_equal(rolling_success(distance, radius=10.0, window=3),
                                  [np.nan, 0, 0, 1, 1, 0, 0])


def test_the_sweep_writes_tables_and_figure(tmp_path, capsys):
    results = tmp_path / "results"
    assert reproduce.main(["baselines", "--quick", "--domain", "point", "--agents", "ppo",
                           "--episodes", "20", "--workers", "1", "--no-progress",
                           "--results", str(results), "--work", str(tmp_path / "runs"),
                           "--markdown"]) == 0
    out = capsys.readouterr().out
    assert all(f"| ppo-{s} | 20 | 1 |" in out for s in baselines.SETTINGS)
    assert (results / "baselines-point-quick.png").stat().st_size > 10_000
    rows = (results / "baselines-point-quick-trials.csv").read_text().splitlines()
    # judged at their own 20 episodes and at the grid's 2000 and 20000, which these runs have
    # not reached: one row a run
    assert (rows[0].startswith("run,method,budget_episodes")
            and len(rows) == 1 + len(baselines.SETTINGS))
    # runs short of the grid's budget are in the tables, so not "left out"; a damaged folder is
    assert " left out " not in out
    (results / "baselines-point-quick" / "point-sac-zoo-s0").mkdir()
    assert reproduce.main(["baselines", "--quick", "--domain", "point", "--results",
                           str(results), "--aggregate-only"]) == 0
    left = [line for line in capsys.readouterr().out.splitlines() if " left out " in line]
    assert left == ["baselines-point-quick: left out baselines-point-quick/point-sac-zoo-s0: "
                    "no config.json"]


@pytest.mark.parametrize("domain_name", ["point", "usv"])
def test_stable_baselines3s_env_checker_passes(domain_name):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(baselines.make_env(domain_name))
    # its one remark: the suite's actions are float64, which SB3 casts
    assert [str(w.message) for w in caught if "float32" not in str(w.message)] == []


def test_a_resumed_agent_trains_on_new_episodes():
    """Its random streams, env included, are seeded apart from the run's start (SB3 reseeds the
    env with the agent's seed, so an env seed alone would not do)."""
    settings = baselines.Settings(agent="ppo", seed=4)
    first = [baselines.make_agent(settings, stream=s).get_env().reset() for s in (0, 0, 3)]
    np.testing.assert_array_equal(first[0], first[1])
    assert not np.allclose(first[0], first[2])


def test_a_run_stopped_before_training_starts_again_as_the_uninterrupted_runs_twin(
        tmp_path, monkeypatch):
    """Its checkpoint holds only the evaluation at 0 episodes: continuing from it with reseeded
    streams would make another run than the uninterrupted one for no training saved (found in
    the 10x sweep: two point PPO runs stopped seconds after their start). The uninterrupted
    run is the oracle, to the bit; a run stopped after training keeps its reseeded streams."""
    monkeypatch.setattr(baselines, "CHECKPOINT_SECONDS", 0.0)  # a checkpoint per evaluation
    settings = baselines.Settings(domain="point", agent="ppo", setting="normalized", seed=6,
                                  episodes=30)
    whole = baselines.train(tmp_path / "whole", settings)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "train_seconds"} for r in rows]

    def stopped_at(k_stop, folder):
        def stop(k, total):
            if k == k_stop:
                raise KeyboardInterrupt  # before that evaluation's checkpoint
        with pytest.raises(KeyboardInterrupt):
            baselines.train(folder, settings, on_evaluation=stop)
        done = torch.load(folder / baselines.CHECKPOINT, weights_only=True)["num_timesteps"]
        return done, strip(baselines.train(folder, settings))

    done, again = stopped_at(1, tmp_path / "before")
    assert done == 0 and again == strip(whole)
    done, later = stopped_at(2, tmp_path / "after")
    assert done == 10 * domains.get("point").horizon
    assert later[:2] == strip(whole)[:2] and later[2:] != strip(whole)[2:]
