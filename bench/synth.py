"""Speed of the synthetic scene renderer and of the analytic point tracks; prints one table.

Usage: OPENBLAS_NUM_THREADS=1 python bench/synth.py [--frames N] [--width W --height H]
       [--camera static|moving|sweep] [--appearance classic|even|random] [--motion-blur SHARE]
       [--scenes NAME... | random]

For each scene: milliseconds per rendered frame (ray casting, texture, labels, kinect noise): the
median and the fastest over the frames after a warm-up frame, and the CPU time of all threads
per frame, which depends less on the load of a shared machine; and the time of ``point_tracks``
for 300 frames x 300 points. The load average is printed too, since the figures depend on it.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from omip_py.synth import SynthOptions, list_scenes, point_tracks
from omip_py.synth.render import Renderer
from omip_py.synth.scenes import get_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30, help="frames rendered per scene")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--scenes", nargs="*", default=list_scenes())
    parser.add_argument("--camera", choices=["moving", "static", "sweep"], default="moving",
                        help="camera of the renderings (static: the static part's hits cached)")
    parser.add_argument("--appearance", choices=["classic", "even", "random"], default="classic",
                        help="the surfaces' look")
    parser.add_argument("--motion-blur", type=float, default=0.0, metavar="SHARE",
                        help="motion blur (share of the frame interval; costs 4 renderings)")
    parser.add_argument("--seed", type=int, default=0, help="seed (of the 'random' family too)")
    args = parser.parse_args()
    import cv2

    cv2.setNumThreads(1)
    focal = 525.0 * args.width / 640.0
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores shared)")
    print(f"{'scene':8s}  {'ms/frame':>8s}  {'min ms':>6s}  {'cpu ms':>6s}  {'tracks s':>8s}")
    all_ms = []
    for name in args.scenes:
        opts = SynthOptions(frames=300, width=args.width, height=args.height, fx=focal, fy=focal,
                            camera=args.camera, hand=True, seed=args.seed,
                            appearance=args.appearance, motion_blur=args.motion_blur)
        r = Renderer(get_scene(name, args.seed), opts)
        r.render(0)
        ms = []
        c0 = time.process_time()
        for k in np.linspace(1, 299, args.frames).astype(int):
            t = time.perf_counter()
            r.render(int(k))
            ms.append((time.perf_counter() - t) * 1000)
        cpu_ms = (time.process_time() - c0) * 1000 / args.frames
        t = time.perf_counter()
        point_tracks(name, SynthOptions(frames=300, seed=args.seed), n_points=300)
        tracks_s = time.perf_counter() - t
        all_ms += ms
        print(f"{name:8s}  {np.median(ms):8.1f}  {np.min(ms):6.1f}  {cpu_ms:6.1f}  "
              f"{tracks_s:8.2f}")
    print(f"all scenes: median {np.median(all_ms):.1f} ms per {args.width}x{args.height} frame "
          f"(kinect noise, {args.camera} camera, hand, {args.appearance} look, "
          f"motion blur {args.motion_blur:g}); "
          f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
