"""How far predicting from exported frames is from predicting in the simulator: one collection
scene written as ``.npy`` and as 16-bit PNG depth, read back, and ranked by a selector; prints
whether the choice is the same, the largest probability difference and the box-centre distance.

    MUJOCO_GL=egl python scripts/analysis/frames_round_trip.py [--checkpoint zoo:selector/grasp] [--scene 3]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from vbes.data.frames import read_frames, write_frames
from vbes.selector.inference import Selector
from vbes.workflows.scenes import simulated_frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="zoo:selector/grasp")
    parser.add_argument("--catalogue", default="grasp-small")
    parser.add_argument("--scene", type=int, default=3)
    args = parser.parse_args()
    exported = simulated_frames(args.catalogue, "test", args.scene, "grasp")
    selector = Selector.load(args.checkpoint, library="grasp-30")
    in_sim = selector.predict(exported.worker.env.unwrapped.render_views(camera_ids=None))
    with tempfile.TemporaryDirectory() as folder:
        for depth in ("npy", "png16"):
            pred = selector.predict_frames(read_frames(write_frames(Path(folder) / depth, exported.frames, depth)))
            dp = max(abs(p - dict(in_sim.ranking)[name]) for name, p in pred.ranking)
            box = float(np.linalg.norm(pred.box_center - in_sim.box_center))
            print(
                f"{depth}: same choice {pred.best == in_sim.best}, "
                f"largest probability difference {dp:.2g}, box {box:.2g} m"
            )
    exported.worker.env.close()


if __name__ == "__main__":
    main()
