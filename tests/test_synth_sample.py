"""The bundled sample is what its README's command makes, small enough, with both motions."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import numpy as np

from omip_py.commands import synth as synth_command
from omip_py.io import open_recording
from omip_py.synth import load_truth, read_labels, scene_truth
from omip_py.synth.render import Renderer
from omip_py.synth.scenes import get_scene

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
BAG = SAMPLE / "cabinet.bag"


def _readme_command() -> argparse.Namespace:
    text = (SAMPLE / "README.md").read_text()
    cmd = re.search(r"```bash\n(omip-py synth .*?)\n```", text, re.S).group(1)
    words = shlex.split(cmd.replace("\\\n", " "))
    parser = argparse.ArgumentParser()
    synth_command.add_arguments(parser)
    return parser.parse_args(words[2:])


def test_sample_is_small_and_holds_both_cabinet_motions():
    size = BAG.stat().st_size + sum(p.stat().st_size for p in BAG.with_name(
        "cabinet.bag.truth").rglob("*") if p.is_file())
    assert size <= 20e6
    truth = load_truth(BAG)
    assert truth.scene == "cabinet" and truth.options.noise == "kinect"
    drawer, door = truth.joint_of("drawer"), truth.joint_of("door")
    assert drawer.values.max() > 0.2 and np.degrees(door.values.max()) > 55  # opens 60 degrees
    assert door.onset > np.nonzero(np.diff(drawer.values))[0].max()  # one after the other
    assert door.onset < truth.n_frames - 40
    assert truth.label_frames[-1] == truth.n_frames - 1


def test_sample_is_made_by_the_documented_command():
    args = _readme_command()
    truth = load_truth(BAG)
    assert args.scene == truth.scene
    assert synth_command._options(args) == truth.options
    fresh = scene_truth(truth.scene, truth.options)
    # Poses and stamps are computed in floating point (trigonometry, matrix products): equal
    # to rounding on any machine, not bit for bit.
    np.testing.assert_allclose(fresh.T_c0_part, truth.T_c0_part, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(fresh.stamps, truth.stamps, rtol=0.0, atol=1e-6)
    # The stored images are those the renderer makes (depth PNG is lossless, colour is JPEG).
    renderer = Renderer(get_scene(truth.scene), truth.options)
    check = {0, 90, truth.n_frames - 1}
    with open_recording(BAG) as rec:
        for frame in rec.frames():
            if frame.index in check:
                expected, ft = renderer.render(frame.index)
                # Ray casting on another CPU may differ in the last bits of a hit, which can
                # move a pixel on an outline to the other surface or flip a depth's millimetre
                # rounding: a few pixels in a thousand, never more than a rounding step off.
                same_hole = np.isnan(frame.depth) == np.isnan(expected.depth)
                assert same_hole.mean() > 0.999
                both = ~np.isnan(frame.depth) & ~np.isnan(expected.depth)
                diff = np.abs(frame.depth[both] - expected.depth[both])
                assert (diff > 1e-6).mean() < 0.002 and np.median(diff) < 1e-6
                assert np.abs(frame.rgb.astype(int) - expected.rgb).mean() < 6
                if frame.index % 10 == 0 or frame.index == truth.n_frames - 1:
                    assert (read_labels(BAG, frame.index) == ft.labels).mean() > 0.999
        assert frame.index == truth.n_frames - 1
