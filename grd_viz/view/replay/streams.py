"""What the replay sends besides single values: per-step scalars as columns, the MuJoCo scene in
3D, frames as JPEG."""

from __future__ import annotations

import io

import numpy as np
import rerun as rr

from grd_viz.view import entities as E

#: Steps of scalars sent as one column (cheap; bench/replay.py measures the file).
CHUNK = 50

def encode_jpeg(frame: np.ndarray, quality: int) -> bytes:
    """Baseline JPEG with optimised Huffman tables (smaller than without, the same pixels)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(frame)).save(buf, format="JPEG", quality=quality, optimize=True)
    return buf.getvalue()


class Columns:
    """Per-step scalars buffered and sent as columns (one send per entity per chunk)."""

    def __init__(self, rec: rr.RecordingStream):
        self.rec = rec
        self.t_global: list[int] = []
        self.t_episode: list[int] = []
        self.data: dict[str, list] = {}

    def add(self, g: int, t: int, values: dict[str, float | np.ndarray]) -> None:
        self.t_global.append(g)
        self.t_episode.append(t)
        for k, v in values.items():
            self.data.setdefault(k, []).append(v)

    def flush(self) -> None:
        if not self.t_global:
            return
        idx = [rr.TimeColumn("step", sequence=self.t_global), rr.TimeColumn("episode_step", sequence=self.t_episode)]
        for ent, vals in self.data.items():
            arr = np.asarray(vals, np.float32).astype(np.float64)  # float32 values: half the bits compress away
            if arr.ndim == 1:
                cols = rr.Scalars.columns(scalars=arr)
            else:  # a vector per step: one scalar batch per row
                cols = rr.Scalars.columns(scalars=arr.reshape(-1)).partition([arr.shape[1]] * arr.shape[0])
            self.rec.send_columns(ent, indexes=idx, columns=cols)
        self.t_global, self.t_episode, self.data = [], [], {}


class Scene:
    """MuJoCo geoms logged once (static), body poses per step as Transform3D columns."""

    def __init__(self, rec: rr.RecordingStream, env):
        import mujoco

        self.rec, self.mujoco = rec, mujoco
        u = env.unwrapped
        self.model, self.data = u.model, u.data
        m = self.model
        self.bodies = sorted({int(b) for b in m.geom_bodyid})
        self.poses: dict[int, tuple[list, list]] = {b: ([], []) for b in self.bodies}
        self.times: list[int] = []
        self._log_geoms()

    def _body_path(self, b: int) -> str:
        name = self.mujoco.mj_id2name(self.model, self.mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
        return E.scene_body(name)

    def _log_geoms(self) -> None:
        m, mj = self.model, self.mujoco
        T = mj.mjtGeom
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            path = f"{self._body_path(b)}/{E.slug(mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g) or f'geom{g}')}"
            size, typ = m.geom_size[g], int(m.geom_type[g])
            rgba = (np.clip(m.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
            pos, q = m.geom_pos[g], m.geom_quat[g]
            self.rec.log(path, rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=[q[1], q[2], q[3], q[0]])),
                         static=True)
            if typ == T.mjGEOM_CAPSULE:
                arch = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]],
                                     colors=[rgba])
            elif typ == T.mjGEOM_CYLINDER:
                arch = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[rgba])
            elif typ == T.mjGEOM_SPHERE:
                arch = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[rgba], fill_mode="solid")
            elif typ == T.mjGEOM_ELLIPSOID:
                arch = rr.Ellipsoids3D(half_sizes=[size], colors=[rgba], fill_mode="solid")
            elif typ == T.mjGEOM_BOX:
                arch = rr.Boxes3D(half_sizes=[size], colors=[rgba], fill_mode="solid")
            elif typ == T.mjGEOM_PLANE:
                hx, hy = (size[0] or 20.0), (size[1] or 20.0)
                arch = rr.Boxes3D(half_sizes=[[hx, hy, 0.001]], colors=[[200, 200, 200, 255]], fill_mode="solid")
            elif typ == T.mjGEOM_MESH:
                mid = int(m.geom_dataid[g])
                v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
                f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
                arch = rr.Mesh3D(vertex_positions=m.mesh_vert[v0:v0 + nv], triangle_indices=m.mesh_face[f0:f0 + nf],
                                 albedo_factor=rgba)
            else:
                continue
            self.rec.log(path, arch, static=True)

    def add(self, g: int) -> None:
        d = self.data
        self.times.append(g)
        for b in self.bodies:
            self.poses[b][0].append(d.xpos[b].copy())
            q = d.xquat[b]
            self.poses[b][1].append([q[1], q[2], q[3], q[0]])

    def flush(self) -> None:
        if not self.times:
            return
        idx = [rr.TimeColumn("step", sequence=self.times)]
        for b in self.bodies:
            tr, qu = self.poses[b]
            self.rec.send_columns(self._body_path(b), indexes=idx,
                                  columns=rr.Transform3D.columns(translation=np.array(tr), quaternion=np.array(qu)))
            self.poses[b] = ([], [])
        self.times = []
