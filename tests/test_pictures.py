"""Pictures: ``rover render`` (legend and height colour bar, both outside the arena), ``rover animate``
(.gif; .mp4 only with ffmpeg) and ``rover report`` (one self-contained HTML page), the page opened in headless
Chromium: a screenshot that is not blank and a page that logged nothing. Small runs, few cycles."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from ga_host.cli.main import main

if TYPE_CHECKING:
    from matplotlib.figure import Figure

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pictures") / "run"
    argv = ["evolve", "--out", str(out), "--generations", "2", "--population", "4", "--offspring", "2"]
    argv += ["--trials", "1", "--cycles", "30", "--workers", "1", "--progress", "none", "--seed", "3"]
    assert main(argv) == 0
    return out


def _pixels(png: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB"), dtype=np.float64)


def _saved_map(run_dir: Path, png: Path, cycles: int = 20) -> Figure:
    """The README's render command's figure, saved to ``png`` (which draws it: the layout is the saved one)."""
    from ga_host.cli.common import load_genome
    from plant.arena import load_terrain
    from plant.render import arena_figure, trajectory

    terr = load_terrain("original")
    poses, res = trajectory(load_genome(str(run_dir)), terr, 0, 0, cycles)
    fig = arena_figure(terr, poses, res)
    fig.savefig(png)
    return fig


def test_render_has_a_legend_and_a_colour_bar(run_dir: Path, tmp_path: Path) -> None:
    fig = _saved_map(run_dir, tmp_path / "map.png")
    assert any("height" in ax.get_ylabel() for ax in fig.axes[1:])  # the colour bar's axis
    assert {"trajectory", "visited square", "rock", "hole"} <= {t.get_text() for t in fig.legends[0].get_texts()}
    assert _pixels(tmp_path / "map.png").std() > 10


def test_render_legend_and_colour_bar_are_outside_the_arena(run_dir: Path, tmp_path: Path) -> None:
    png = tmp_path / "map.png"
    fig = _saved_map(run_dir, png)
    renderer = fig.canvas.get_renderer()
    arena, colour_bar = fig.axes[0], fig.axes[1]
    assert colour_bar.get_ylabel().startswith("terrain height")
    legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert len(legends) == 1
    assert _pixels(png).shape[:2] == (renderer.height, renderer.width)  # the boxes are in the saved image's pixels
    arena_box = arena.get_window_extent(renderer)  # the map itself
    arena_tight = arena.get_tightbbox(renderer)  # with its ticks, labels and title
    legend_box = legends[0].get_window_extent(renderer)
    bar_box = colour_bar.get_tightbbox(renderer)  # the bar with its ticks and label
    assert not legend_box.overlaps(arena_tight), (legend_box, arena_tight)
    assert not bar_box.overlaps(arena_box), (bar_box, arena_box)
    assert not legend_box.overlaps(colour_bar.get_window_extent(renderer))
    for box in (legend_box, bar_box):  # and both are in the picture, not cut off
        assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= renderer.width and box.y1 <= renderer.height


def test_fig4_has_integer_generation_ticks(run_dir: Path, tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ga_host.analyses import runs_curves
    from ga_host.plots import plot_curves

    ticks: list[float] = []
    real_savefig = plt.Figure.savefig

    def spy(fig: plt.Figure, *a: object, **k: object) -> None:
        fig.canvas.draw()
        ticks.extend(t for t in fig.axes[0].get_xticks() if fig.axes[0].get_xlim()[0] <= t <= fig.axes[0].get_xlim()[1])
        real_savefig(fig, *a, **k)

    plt.Figure.savefig = spy  # type: ignore[method-assign]
    try:
        plot_curves(runs_curves([str(run_dir)]), tmp_path / "fig4.png")  # 2 generations: 0 and 1
    finally:
        plt.Figure.savefig = real_savefig  # type: ignore[method-assign]
    assert ticks and all(float(t).is_integer() for t in ticks)


def test_animate_writes_a_gif_and_refuses_mp4_without_ffmpeg(run_dir: Path, tmp_path: Path, capsys) -> None:
    from PIL import Image

    gif = tmp_path / "trial.gif"
    assert main(["animate", str(run_dir), "--cycles", "40", "--every", "10", "--out", str(gif)]) == 0
    im = Image.open(gif)
    assert im.n_frames == 5  # cycles 0, 10, 20, 30 and the end after cycle 40
    frames = []
    for i in range(im.n_frames):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    assert any(np.abs(frames[0] - f).sum() > 0 for f in frames[1:])  # the rover moves
    if shutil.which("ffmpeg") is None:
        assert main(["animate", str(run_dir), "--cycles", "10", "--out", str(tmp_path / "t.mp4")]) == 2
        assert "needs ffmpeg" in capsys.readouterr().err
    assert main(["animate", str(run_dir), "--cycles", "10", "--out", str(tmp_path / "t.avi")]) == 2


@pytest.fixture(scope="module")
def report(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report") / "report.html"
    assert main(["report", str(run_dir), "--cycles", "30", "--out", str(out), "--quiet"]) == 0
    return out


def test_report_is_one_self_contained_file(report: Path) -> None:
    page = report.read_text()
    srcs = re.findall(r'src="([^"]*)"', page)
    assert len(srcs) == 5  # Fig. 4, three terrains, the animation
    assert all(s.startswith(("data:image/png;base64,", "data:image/gif;base64,")) for s in srcs)
    assert "http://" not in page and "https://" not in page and "file:" not in page
    assert "hall of fame" in page and "<table>" in page


def _chromium(page: Path, shot: Path, profile: Path) -> list[str]:
    """Open ``page`` headless, screenshot it; the page's console lines (Chromium logs them as CONSOLE)."""
    assert CHROMIUM is not None
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-extensions",
        f"--user-data-dir={profile}",
        "--enable-logging=stderr",
        "--v=0",
        "--window-size=1000,1400",
        f"--screenshot={shot}",
        page.resolve().as_uri(),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and shot.is_file(), r.stderr[-2000:]
    return [ln for ln in r.stderr.splitlines() if ":CONSOLE" in ln]


@pytest.mark.skipif(CHROMIUM is None, reason="Debian package chromium not installed (.ci/run installs it)")
def test_report_in_headless_chromium_is_not_blank_and_logs_no_errors(report: Path, tmp_path: Path) -> None:
    shot = tmp_path / "report.png"
    console = _chromium(report, shot, tmp_path / "profile")
    assert console == []
    px = _pixels(shot)
    assert px.std() > 10 and (px < 200).mean() > 0.02  # text and figures, not a white page
    # the check can fail: a page with a console error and a missing image is caught
    bad = tmp_path / "bad.html"
    bad.write_text('<html><body><p>x</p><img src="missing.png"><script>console.error("boom")</script></body></html>')
    assert any("boom" in ln for ln in _chromium(bad, tmp_path / "bad.png", tmp_path / "profile2"))
