"""Offscreen video under EGL: decodable files, moving frames, visible USBL noise markers."""

import os
import pathlib
import subprocess
import sys

import imageio.v2 as imageio
import mujoco
import numpy as np
import pytest

import envs
from envs import common
from hetpg import domains, render
from hetpg.commands import render as render_command
from hetpg.data import collect

SCRIPT = pathlib.Path(__file__).resolve().parent.parent / "scripts" / "render.py"


def _magenta(frame):
    """Mask of marker-coloured pixels: red and blue high, green low (nothing in the models)."""
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (r > 150) & (b > 110) & (g < 90)


def test_two_second_clip_decodes_with_expected_frames(tmp_path):
    # USV at 5 m/s: 7 control steps + the start = 8 frames, at 4 fps a 2 s clip.
    out = tmp_path / "clip.mp4"
    result = render.render_video("usv", domains.get("usv").make_policy(), out, width=160,
                                 height=120, fps=4, steps=7, progress=False)
    assert result.frames == 8 and result.path == out and out.is_file()
    reader = imageio.get_reader(out, format="FFMPEG")
    meta = reader.get_meta_data()
    frames = [frame for frame in reader]
    reader.close()
    assert len(frames) == 8
    assert meta["fps"] == pytest.approx(4.0)
    assert meta["duration"] == pytest.approx(2.0, abs=0.3)
    assert all(frame.shape == (120, 160, 3) for frame in frames)
    for a, b in zip(frames[:-1], frames[1:]):
        assert np.abs(a.astype(int) - b.astype(int)).mean() > 0.5  # the scene moves
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_noise_markers_are_in_the_scene_and_the_frame():
    domain = domains.get("usv")
    env = envs.load("usv", "navigate", task_kwargs={"random": 3})
    policy = domain.make_policy()
    with render.VideoRenderer(env.physics, 320, 240) as renderer:  # the tracking camera
        overlay = render.make_overlay(env.physics, height=240)
        frames = list(render.episode_frames(env, domain, policy, renderer, overlay, steps=10))
        steps = len(overlay.positions)
        assert steps == 11 and len(frames) == 11
        # Scene: the model's geoms, then trail segments, markers, the sigma circle.
        renderer.renderer.update_scene(renderer.data, camera="tracking")
        base = renderer.scene.ngeom
        added = overlay.add_to(renderer.scene)
        assert added == (steps - 1) + steps + render.RING_SEGMENTS
        boxes = [renderer.scene.geoms[i] for i in range(base, base + added)
                 if renderer.scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_BOX]
        markers = np.array([g.pos for g in boxes])
        np.testing.assert_allclose(markers, np.array(overlay.measurements))
        # Markers are the USBL measurements: near the true positions, but scattered (sigma >= 1 m).
        errors = np.linalg.norm((markers - np.array(overlay.positions))[:, :2], axis=1)
        sigma = common.usbl_noise_sd(60.0, *common.usbl_noise_parameters(env.physics))
        assert np.all(errors < 6 * sigma) and errors.mean() > 0.3
        decorated = renderer.frame(overlay)
        plain = renderer.frame(None)
    assert _magenta(decorated).sum() > 50
    assert _magenta(plain).sum() == 0


def test_video_returns_are_the_true_episode_returns(tmp_path):
    domain = domains.get("point")
    result = render.render_video("point", domain.make_policy(), tmp_path / "v.gif", width=64,
                                 height=48, episodes=2, seed=5, progress=False)
    env = domain.make_env("fixed", 5)  # the same environment seed: episodes 1 and 2 replayed
    expected = []
    for _ in range(2):
        log = collect(env, domain, domain.make_policy(), 1)
        expected.append(log.rewards.sum())
    np.testing.assert_allclose(result.returns, expected, rtol=1e-12)


@pytest.mark.parametrize("name, kind", [("clip.gif", "gif"), ("frames", "png")])
def test_gif_and_png_folder(tmp_path, name, kind):
    out = tmp_path / name
    result = render.render_video("point", domains.get("point").make_policy(), out, width=64,
                                 height=48, fps=5, steps=2, progress=False)
    assert result.format == kind and result.frames == 3
    if kind == "gif":
        frames = imageio.mimread(out)
    else:
        frames = [imageio.imread(p) for p in sorted(out.glob("frame-*.png"))]
    assert len(frames) == 3 and frames[0].shape[:2] == (48, 64)


def test_bad_arguments_name_themselves(tmp_path):
    policy = domains.get("usv").make_policy()
    with pytest.raises(ValueError, match="out"):
        render.render_video("usv", policy, tmp_path / "x.avi", progress=False)
    with pytest.raises(ValueError, match="camera"):
        render.render_video("usv", policy, tmp_path / "x.mp4", camera="nope", progress=False)
    with pytest.raises(ValueError, match="width/height"):
        render.render_video("usv", policy, tmp_path / "x.mp4", width=161, height=120,
                            steps=1, progress=False)
    assert not list(tmp_path.iterdir())


def test_missing_backend_names_the_osmesa_fallback(monkeypatch):
    def fail(*args, **kwargs):
        raise ImportError("Cannot initialize a EGL device display")

    monkeypatch.setattr(mujoco, "Renderer", fail)
    env = envs.load("point", "navigate")
    with pytest.raises(render.RenderBackendError, match="MUJOCO_GL=osmesa") as error:
        render.VideoRenderer(env.physics, 64, 48)
    assert "libosmesa6" in str(error.value) and "egl" in str(error.value)


def test_script_reports_a_missing_run_without_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--run", str(tmp_path / "nowhere"), "--out",
         str(tmp_path / "x.mp4")], capture_output=True, text=True)
    assert result.returncode == 2
    assert f"argument --run: {tmp_path / 'nowhere'} does not exist" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("args, message", [
    (["--domain", "usv", "--out", "{tmp}/x.avi"],
     "argument --out: expected a .mp4 or .gif file or a folder for PNG frames, got '{tmp}/x.avi'"),
    (["--run", "{tmp}/nowhere", "--out", "{tmp}/x.mp4"],
     "argument --run: {tmp}/nowhere does not exist"),
    (["--run", "{tmp}/empty", "--out", "{tmp}/x.mp4"],
     "argument --run: {tmp}/empty is not a hetpg run directory"),
    (["--domain", "usv", "--camera", "nope", "--out", "{tmp}/x.gif"],
     "argument --camera: the model has no camera 'nope'"),
])
def test_command_errors_name_the_option(tmp_path, capsys, args, message):
    (tmp_path / "empty").mkdir()
    argv = [a.format(tmp=tmp_path) for a in args] + ["--no-progress"]
    with pytest.raises(SystemExit) as exit:
        render_command.main(argv)
    assert exit.value.code == 2
    assert f"hetpg-render: error: {message.format(tmp=tmp_path)}" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["empty"]
