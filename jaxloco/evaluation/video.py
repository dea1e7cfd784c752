"""Render recorded robot trajectories with the Menagerie meshes (headless MuJoCo renderer).

Set ``MUJOCO_GL=egl`` (or ``osmesa``) on a machine without a display. The camera follows the
base; the command of each episode is written on its frames. ``.gif`` is written with
Pillow; ``.mp4`` needs imageio with its ffmpeg plugin.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import mujoco
import numpy as np


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A renderer with room for every geom of ``model``: a terrain built from boxes has some
    15,000, over the default 10,000, and the robot's geoms, after the world's, would be the
    ones left out."""
    return mujoco.Renderer(model, height, width, max_geom=max(10000, model.ngeom + 1000))


def render(qpos_episodes: Sequence[np.ndarray], commands: Sequence[Any], path: str | Path,
           model: mujoco.MjModel, ctrl_dt: float = 0.02, fps: int = 10,
           size: tuple[int, int] = (256, 192),
           mocap: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> Path:
    """qpos_episodes: per episode a [T, nq] array in ``model``'s qpos layout; commands: per
    episode its velocity command [3], or a label to write on its frames.

    model: the scene to draw them in, with the robot's meshes (``sim2sim.native_model`` for the
    stock scene; ``terrain_scene`` for an env's height field and objects). mocap: per episode
    the (positions, quaternions) of the scene's mocap bodies (a task's fixtures)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from PIL import Image, ImageDraw

    model.vis.headlight.ambient[:] = 0.8  # dark robots: light them from the camera
    model.vis.headlight.diffuse[:] = 0.8
    data = mujoco.MjData(model)
    width, height = size
    renderer = make_renderer(model, height, width)
    camera = mujoco.MjvCamera()  # a free camera whose look-at point follows the base
    camera.elevation, camera.azimuth = -15.0, 135.0
    # 3.5 m for the H1 (base ~1 m up), closer for a smaller robot: scaled by the first
    # frame's base height
    first = np.asarray(qpos_episodes[0])[0, 2] if len(qpos_episodes) else 1.0
    camera.distance = 3.5 * float(np.clip(first, 0.5, 1.0))
    every = max(1, int(round(1.0 / (fps * ctrl_dt))))
    frames = []
    for k, (qpos, command) in enumerate(zip(qpos_episodes, commands)):
        label = (command if isinstance(command, str) else
                 f"cmd v_x {command[0]:+.2f} v_y {command[1]:+.2f} w_z {command[2]:+.2f}")
        if mocap is not None:
            data.mocap_pos[:], data.mocap_quat[:] = mocap[k]
        for q in np.asarray(qpos)[::every]:
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            camera.lookat[:] = [q[0], q[1], max(q[2] - 0.2, 0.3)]
            renderer.update_scene(data, camera)
            image = Image.fromarray(renderer.render())
            ImageDraw.Draw(image).text((6, 6), label, fill=(255, 255, 255))
            frames.append(image)
    renderer.close()
    path = Path(path)
    if not frames:
        raise ValueError("no frames to render")
    if path.suffix.lower() == ".gif":
        # One small palette without dithering keeps a GIF of a few seconds near a megabyte.
        palette = frames[len(frames) // 2].quantize(colors=64, dither=Image.Dither.NONE)
        frames = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
        frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps),
                       loop=0)
    else:
        try:
            import imageio.v2 as imageio

            imageio.mimwrite(path, [np.asarray(f) for f in frames], fps=fps)
        except Exception as err:  # no ffmpeg plugin
            raise RuntimeError(f"could not write {path} ({err}); use a .gif path, or install "
                               "imageio[ffmpeg]") from None
    return path


def terrain_scene(env) -> mujoco.MjModel:
    """A rendering model of ``env``'s robot (with its meshes) on the env's ground."""
    from jaxloco.sim.robot import build_spec

    hfield = env.terrain.mujoco_hfield() if env.terrain is not None else None
    spec = build_spec(env.robot, env.config.physics, visual=True, hfield=hfield)
    env.add_to_scene(spec)
    return spec.compile()
