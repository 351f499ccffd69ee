"""Make the README's viewer screenshot (``docs/viewer.png``): one assisted throw of a synthetic
operator, run through the client and the simulated arm in lock-step with the in-process
planner, shown in ``throwopt view``'s page just before the ball's release and rendered by a headless
Chromium.

    python scripts/viewer_screenshot.py [--out docs/viewer.png] [--size 960x600] [--port 7950]

Needs the ``view`` extra (viser) and a Chromium (``chromium`` on the PATH or
``$THROWOPT_CHROMIUM``). Takes about half a minute.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from matplotlib import image

from throwopt.experiment.trials import synthetic_trials
from throwopt.planner.envelope import reachable_speed
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel, load_model
from throwopt.services.browser import HeadlessBrowser
from throwopt.services.viewer import ArmViewer
from throwopt.sim.lockstep import simulate
from throwopt.sim.scene import PlannedPath, SceneTrack

#: The synthetic operator and throw shown (``synthetic_trials(8, SEED)[INDEX]``).
SEED, INDEX = 23, 4
#: The instant shown: this long before the ball's release [s].
BEFORE_RELEASE_S = 0.04


def throw_track(model: RobotModel) -> tuple[SceneTrack, float]:
    """The assisted throw as a track, and its release time [s]."""
    recording = synthetic_trials(8, SEED)[INDEX].recording
    plans: list[Plan] = []
    payload = simulate(
        recording,
        mode="assist",
        model=model,
        envelope=reachable_speed(model.urdf_path),
        planner_latency_s=0.01,
        executed=plans,
    )
    commands, ball = payload["commands"], payload["ball"]
    start_s = payload["plan"]["start_t_s"]
    if payload["plan"]["outcome"] != "accepted" or not plans or start_s is None:
        raise SystemExit(f"the throw got no plan: {payload['plan']}")
    plan = plans[-1]  # the one the arm threw with
    assert plan.frames is not None and plan.release is not None
    shown = [
        PlannedPath.from_frames(
            model,
            float(start_s),
            plan.status.value,
            plan.frames.q_rad,
            plan.frames.release_index,
            plan.release.ball_position_m,
            plan.release.ball_velocity_mps,
        )
    ]
    track = SceneTrack.build(
        model,
        commands["t_s"],
        commands["q_cmd_rad"],
        measured_q_rad=commands["measured_q_rad"],
        alpha=commands["alpha"],
        mode=commands["phase"],
        operator=recording,
        plans=shown,
        flight_t_s=np.asarray(ball["samples"]["t_s"]),
        flight_m=np.asarray(ball["samples"]["position_m"]),
    )
    return track, float(ball["release_t_s"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/viewer.png")
    parser.add_argument("--size", default="960x600", help="WIDTHxHEIGHT in pixels")
    parser.add_argument("--port", type=int, default=7950)
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    model = load_model()
    track, release_s = throw_track(model)
    viewer = ArmViewer(model, port=args.port)
    try:
        viewer.show(track.frame_at(viewer.geometry, release_s - BEFORE_RELEASE_S))
        with HeadlessBrowser(viewer.url, width=width, height=height):
            client = viewer.wait_for_browser(60.0)
            if client is None:
                raise SystemExit("the headless Chromium did not open the page")
            picture = viewer.render(client, width=width, height=height)
    finally:
        viewer.close()
    out = Path(args.out)
    image.imsave(out, picture)
    print(f"{out}: {width}x{height}, {out.stat().st_size // 1024} KiB ({model.urdf_path.name})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
