"""Draw one frame of a foxglove export's /scene with matplotlib: what Foxglove's 3D panel shows, from above.

    python tools/scene_figure.py RUN.foxglove.mcap --t 2.5 --out docs/figures/foxglove_scene.png

The frame nearest ``--t`` seconds after the first scene, drawn by
``passive_haptics.records.foxglove.draw_scene`` from the same SceneUpdate
entities the live bridge sends. Not a Foxglove screenshot.
"""

from __future__ import annotations

import argparse
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from passive_haptics.records.foxglove import FORCE_SCALE_M_PER_N, SCENE_TOPIC, draw_scene  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mcap", help="an export of `phd log export --format foxglove`")
    ap.add_argument("--t", type=float, default=2.5, help="seconds after the first scene")
    ap.add_argument("--out", required=True, help="PNG to write")
    args = ap.parse_args()
    with open(args.mcap, "rb") as fh:
        scenes = [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(fh).iter_messages(topics=[SCENE_TOPIC])]
    t0 = scenes[0][0]
    t, scene = min(scenes, key=lambda s: abs((s[0] - t0) / 1e9 - args.t))
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    draw_scene(scene, ax)
    ax.set_xlim(-0.3, 0.3)
    ax.set_ylim(0.0, 0.6)
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"/scene at t = {(t - t0) / 1e9:.2f} s (forces {FORCE_SCALE_M_PER_N * 100:g} cm/N)\n"
                 "red: desired F_Cd, green: displayed, grey: reference forces, orange: passive FME", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
