"""The pictures (roadmap.plot, roadmap.render) and the ``trm`` command line (roadmap.cli).

The end-to-end test runs ``trm demo`` once at a tiny size (12 nodes), then
``trm plan`` and ``trm render`` on the map it saved; the rest checks the
pictures' sizes and content and the one-line errors with exit status 2.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from ngik_jax.errors import InvalidParameterError, ShapeError, UnknownNameError
from ngik_jax.robots import icub
from ngik_jax.world import default_world, move
from roadmap import Roadmap, load, save
from roadmap.cli import _protect_numbers, main
from roadmap.plot import plot_map
from roadmap.render import animate, render_frames, render_postures

W, H = 96, 72  # small tiles keep software rendering fast


@pytest.fixture(scope="module")
def robot():
    return icub("table")


@pytest.fixture(scope="module")
def postures(robot):
    """Home, and home with the left arm raised (shoulder pitch and roll)."""
    raised = np.array(robot.home)
    raised[robot.motor("l_shoulder_pitch")] = -1.4
    raised[robot.motor("l_shoulder_roll")] = 1.2
    return np.stack([robot.home, raised])


def tiles(grid: np.ndarray, w: int = W, h: int = H) -> list[np.ndarray]:
    rows, cols = grid.shape[0] // h, grid.shape[1] // w
    return [grid[r * h : (r + 1) * h, c * w : (c + 1) * w] for r in range(rows) for c in range(cols)]


# ------------------------------------------------------------ robot pictures


@pytest.mark.parametrize("backend", ["auto", "matplotlib"])
def test_render_postures_writes_a_grid_of_the_requested_size(robot, postures, tmp_path, backend):
    q = np.stack([postures[0], postures[1], postures[0]])
    out = tmp_path / "grid.png"
    grid = render_postures(robot, q, out, size=(W, H), cols=2, labels=["", "", ""], backend=backend)
    assert grid.shape == (2 * H, 2 * W, 3) and grid.dtype == np.uint8
    np.testing.assert_array_equal(iio.imread(out)[..., :3], grid)
    a, b, c, blank = tiles(grid)
    assert np.array_equal(a, c)  # same posture, same picture
    assert np.abs(a.astype(int) - b).mean() > 1.0  # the raised arm shows
    assert a.std() > 10  # a scene, not a flat colour
    assert (blank == 255).all()  # the unused tile stays white


def test_render_postures_with_two_cameras_stacks_one_row_per_camera(robot, postures, tmp_path):
    grid = render_postures(robot, postures, tmp_path / "two.png", size=(W, H), camera=["front", "side"])
    assert grid.shape == (2 * H, 2 * W, 3)
    front, _, side, _ = tiles(grid)
    assert np.abs(front.astype(int) - side).mean() > 5.0  # another viewpoint


def test_render_frames_shows_the_moved_table_and_the_target(robot, postures):
    world = default_world(robot)
    moved = move(robot, world, "table", pos=np.asarray(world.mocap_pos[0]) + [0.0, 0.0, -0.3])
    f = render_frames(robot, postures[:1], world=world, size=(W, H), quality="fast")[0]
    g = render_frames(robot, postures[:1], world=moved, size=(W, H), quality="fast")[0]
    assert f.shape == (H, W, 3)
    assert np.abs(f.astype(int) - g).mean() > 1.0
    red = render_frames(robot, postures[:1], world=world, size=(W, H), quality="fast", targets=[[0.3, 0.0, 0.1]])[0]
    reddish = lambda img: np.sum((img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80))
    assert reddish(red) > reddish(f) + 5


def test_pictures_fall_back_to_matplotlib_without_opengl(robot, postures, monkeypatch):
    from roadmap import render

    monkeypatch.setattr(render, "_gl_context", lambda width, height: None)
    frames = render_frames(robot, postures, size=(W, H))
    assert frames.shape == (2, H, W, 3) and frames[0].std() > 10
    assert np.abs(frames[0].astype(int) - frames[1]).mean() > 1.0
    with pytest.raises(RuntimeError, match="no OpenGL context"):
        render_frames(robot, postures, size=(W, H), backend="mujoco")


def test_render_rejects_bad_cameras_sizes_and_postures(robot, postures, tmp_path):
    with pytest.raises(UnknownNameError, match="front"):
        render_postures(robot, postures, tmp_path / "x.png", camera="frnt")
    with pytest.raises(InvalidParameterError, match="offscreen buffer"):
        render_frames(robot, postures, size=(5000, 100))
    with pytest.raises(ShapeError):
        render_frames(robot, postures[:, :10])
    with pytest.raises(InvalidParameterError, match="labels"):
        render_postures(robot, postures, tmp_path / "x.png", size=(W, H), labels=["one"])
    assert not (tmp_path / "x.png").exists()


def test_animate_subsamples_and_plays_in_real_time(robot, postures, tmp_path):
    path = np.linspace(postures[0], postures[1], 200)
    times = np.linspace(0.0, 2.0, 200)
    out = animate(robot, path, tmp_path / "a.gif", times=times, size=(W, H), max_frames=12)
    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (12, H, W)
    assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 1.0
    durations = [iio.immeta(out, index=i)["duration"] for i in range(12)]
    assert sum(durations[:-1]) == pytest.approx(2000, abs=60)  # 11 steps of 2 s / 11
    assert durations[-1] >= durations[0]  # lingers on the goal


# -------------------------------------------------------------- map pictures


def reach_like_roadmap(robot, n: int = 60, dim: int = 2) -> Roadmap:
    """A roadmap shaped like a reach map: a grid of task points in a box."""
    rng = np.random.default_rng(0)
    rm = Roadmap(robot.motor_names, model_name=robot.name, model_hash=robot.model_hash)
    lower, upper = [0.14, -0.02, 0.0][:dim], [0.40, 0.30, 0.2][:dim]
    rm.add_map(
        "reach",
        task_dim=dim,
        task={"kind": "position", "frame": "l_palm", "lower": lower, "upper": upper, "labels": ["x", "y", "z"][:dim]},
    )
    t = rng.uniform(lower, upper, (n, dim))
    q = np.asarray(robot.home) + 0.3 * np.pad(t, ((0, 0), (0, robot.n_motors - dim)))
    rm.add_nodes(q, t, rng.uniform(0.1, 2.0, n))
    rm.connect_knn(4, lambda a, b: np.ones(len(a), bool))
    return rm


def test_plot_map_draws_nodes_and_a_highlighted_path(robot, tmp_path):
    rm = reach_like_roadmap(robot)
    plain = iio.imread(plot_map(rm, tmp_path / "plain.png"))
    path = plot_map(rm, tmp_path / "path.png", path_nodes=[0, 5, 9], goal=[0.3, 0.2], start=[0.2, 0.1])
    drawn = iio.imread(path)
    assert plain.shape == drawn.shape and plain.shape[0] > 400
    red = lambda img: np.sum((img[..., 0] > 180) & (img[..., 1] < 80) & (img[..., 2] < 80))
    assert red(drawn) > red(plain) + 200  # the red path
    three = iio.imread(plot_map(reach_like_roadmap(robot, dim=3), tmp_path / "3d.png"))
    assert three.std() > 10


def test_plot_map_without_a_path_returns_the_figure_and_writes_nothing(robot, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    monkeypatch.chdir(tmp_path)
    rm = reach_like_roadmap(robot)
    fig = plot_map(rm, path_nodes=[0, 5, 9], goal=[0.3, 0.2])
    assert isinstance(fig, Figure) and list(tmp_path.iterdir()) == []
    ax = fig.axes[0]  # the map, then its colour bar
    assert len(fig.axes) == 2 and ax.get_xlabel() == "x (m)" and "reach" in ax.get_title()
    assert any(len(c.get_offsets()) == 60 for c in ax.collections)  # the 60 nodes
    assert any(line.get_label() == "planned path" and len(line.get_xdata()) == 3 for line in ax.lines)
    fig.canvas.draw()  # a figure of its own (Agg canvas), drawable as it is
    assert np.asarray(fig.canvas.buffer_rgba()).std() > 10


def test_plot_map_draws_into_given_axes_and_saves_their_whole_figure(robot, tmp_path):
    from matplotlib.figure import Figure

    rm = reach_like_roadmap(robot)
    fig = Figure(figsize=(9, 4))
    left, right = fig.subplots(1, 2)
    assert plot_map(rm, ax=right, title="right panel") is fig
    assert right.get_title() == "right panel" and not left.has_data() and right.has_data()
    assert len(fig.axes) == 3  # the two panels and the right one's colour bar
    sub = Figure().subfigures(1, 2)[1]  # axes in a subfigure: the whole figure is returned
    assert plot_map(rm, ax=sub.add_subplot()) is sub.figure
    out = plot_map(rm, tmp_path / "panels" / "two.png", ax=left)
    assert out == tmp_path / "panels" / "two.png"
    assert iio.imread(out).shape[:2] == (400, 900)  # the whole 9 x 4 inch figure at 100 dpi
    three = Figure().add_subplot(projection="3d")
    assert plot_map(reach_like_roadmap(robot, n=10, dim=3), ax=three) is three.figure


def test_plot_map_rejects_bad_arguments(robot, tmp_path):
    rm = reach_like_roadmap(robot, n=10)
    with pytest.raises(UnknownNameError, match="reach"):
        plot_map(rm, tmp_path / "m.png", map="raech")
    with pytest.raises(UnknownNameError, match="not in the roadmap"):
        plot_map(rm, tmp_path / "m.png", path_nodes=[0, 99])
    with pytest.raises(ShapeError):
        plot_map(rm, tmp_path / "m.png", goal=[0.1, 0.2, 0.3])
    with pytest.raises(InvalidParameterError, match="dims"):
        plot_map(rm, tmp_path / "m.png", dims=(0, 5))
    from matplotlib.figure import Figure

    with pytest.raises(InvalidParameterError, match="matplotlib axes"):
        plot_map(rm, ax=Figure())
    with pytest.raises(InvalidParameterError, match="3-D axes"):
        plot_map(reach_like_roadmap(robot, n=10, dim=3), ax=Figure().add_subplot())
    with pytest.raises(InvalidParameterError, match="2-D axes"):
        plot_map(rm, ax=Figure().add_subplot(projection="3d"))
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------- command-line errors


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("trm: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_plan_on_a_missing_file_exits_2_with_one_line(capsys, tmp_path):
    code, _, err = run_cli(capsys, "plan", tmp_path / "nope.trm", "--goal", "0.3,0.1")
    assert code == 2
    assert "nope.trm" in one_line_error(err) and "no such file" in err


def test_plan_on_corrupt_and_foreign_files_exits_2(capsys, tmp_path, robot):
    junk = tmp_path / "junk.trm"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    code, _, err = run_cli(capsys, "plan", junk, "--goal", "0.3,0.1")
    assert code == 2 and "not an ngik-jax roadmap file" in one_line_error(err)

    good = tmp_path / "good.trm"
    rm = reach_like_roadmap(robot, n=8)
    rm.meta.maps["reach"]["scene"] = "table"
    save(rm, good)
    data = bytearray(good.read_bytes())
    data[-5] ^= 0xFF
    bad = tmp_path / "flipped.trm"
    bad.write_bytes(bytes(data))
    code, _, err = run_cli(capsys, "plan", bad, "--goal", "0.3,0.1")
    assert code == 2 and "checksum" in one_line_error(err)

    other = Roadmap(robot.motor_names, model_name="icub_upper_body/table", model_hash="0" * 64)
    other.add_map("reach", task_dim=2, scene="table")
    save(other, tmp_path / "other.trm")
    code, _, err = run_cli(capsys, "plan", tmp_path / "other.trm", "--goal", "0.3,0.1")
    assert code == 2 and "was built for" in one_line_error(err)


def test_resuming_a_checkpoint_grown_with_other_map_arguments_is_refused(capsys, tmp_path, robot):
    from roadmap.io import roadmap_to_state, save_checkpoint
    from roadmap.maps import reach

    spec = reach(spacing=0.05)
    rm = Roadmap(robot.motor_names, model_name=robot.name, model_hash=robot.model_hash)
    rm.add_map(spec.name, task_dim=spec.task_dim, spacing=spec.spacing, **spec.describe())
    from roadmap.cli import grow_settings
    from roadmap.settings import GrowStats

    state = {f"roadmap.{k}": v for k, v in roadmap_to_state(rm).items()}
    state.update(
        {
            "grower.map": "reach",
            "grower.seed": 0,
            "grower.round": 0,
            "grower.idle": 0,
            "grower.fingerprint": grow_settings(10, preset="cpu").fingerprint(),
            "grower.stats": GrowStats().to_json(),
        }
    )
    save_checkpoint(tmp_path / "reach.ckpt", state)
    code, _, err = run_cli(capsys, "build", "reach", "--out", tmp_path, "--resume", "--quiet")
    assert code == 2 and "spacing 0.05" in one_line_error(err)


def test_negative_numbers_are_values_not_options():
    assert _protect_numbers(["--goal", "-0.1,0.2", "-q"]) == ["--goal", " -0.1,0.2", "-q"]
    from roadmap.cli import _parser

    args = _parser().parse_args(
        _protect_numbers(["plan", "m.trm", "--goal", "-0.1,0.2", "--move-obstacle", "table", "-0.5,0,-0.1"])
    )
    assert args.goal == (-0.1, 0.2) and args.move_obstacle == [["table", " -0.5,0,-0.1"]]


def test_bad_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plan", "m.trm", "--goal", "a,b"])
    assert exc.value.code == 2
    assert "comma-separated numbers" in capsys.readouterr().err
    code, _, err = run_cli(capsys, "build", "no_such_map", "--nodes", "5")
    assert code == 2 and "unknown map 'no_such_map'" in one_line_error(err)
    for seed in ("-1", str(2**32), str(2**64)):  # -1 used to fail after round 1, 2**64 with an OverflowError
        with pytest.raises(SystemExit) as exc:
            main(["build", "reach", "--seed", seed])
        assert exc.value.code == 2
        assert "a seed is an integer in [0, 2**32 - 1]" in capsys.readouterr().err


# ---------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TRM_DEMO_NODES", "12")
        code = main(["demo", "--out", str(out), "--quiet"])
    return code, out


def test_demo_builds_plans_and_draws(demo, robot, capsys):
    code, out = demo
    assert code == 0
    for name in ("reach_map.png", "plan_map.png", "plan_postures.png"):
        img = iio.imread(out / name)
        assert img.ndim == 3 and img.shape[0] > 100 and img.std() > 10, name
    gif = iio.imread(out / "plan.gif", index=None)
    assert gif.ndim == 4 and len(gif) >= 2
    rm = load(out / "reach.trm", model_hash=robot.model_hash, motor_names=robot.motor_names)
    assert 2 <= len(rm) <= 12 and rm.num_edges > 0
    assert rm.meta.info["trm"]["map"] == "reach"


def test_plan_and_render_on_the_demo_map(demo, capsys, tmp_path):
    _, out = demo
    rm = load(out / "reach.trm")
    goal = rm.tasks["reach"][-1]
    code, stdout, err = run_cli(
        capsys, "plan", out / "reach.trm", "--goal", f"{goal[0]},{goal[1]}", "--out", tmp_path, "--quiet"
    )
    assert code == 0, err
    assert "plan:" in stdout and str(tmp_path / "plan.gif") in stdout
    assert (tmp_path / "plan_postures.png").stat().st_size > 1000

    code, _, err = run_cli(
        capsys, "plan", out / "reach.trm", "--goal", "0.3,0.1", "--quiet", "--move-obstacle", "tabel", "0,0,0"
    )
    assert code == 2 and "did you mean 'table'" in one_line_error(err)
    code, _, err = run_cli(capsys, "plan", out / "reach.trm", "--goal", "0.3,0.1,0.1", "--quiet")
    assert code == 2 and "3 coordinates" in one_line_error(err)

    code, stdout, err = run_cli(capsys, "render", out / "reach.trm", "--out", tmp_path, "--quiet")
    assert code == 0, err
    assert Path(tmp_path / "reach_nodes.png").stat().st_size > 1000
    assert iio.imread(tmp_path / "reach_map.png").std() > 10
