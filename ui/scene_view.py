"""The 3D view of a trial (pyvista): floor, plates, markers, GRF arrows, skeleton.

Every actor is built once when a trial opens (:meth:`SceneView.set_trial`); moving the
time cursor only changes data in place: the marker points are overwritten, the vertex
list is rebuilt only when the set of visible markers changes, and each arrow, bone and
the centre of mass move by their actor's user matrix, precomputed for every frame with
numpy when the trial opens (arrows and bones are actors of a few shared unit shapes,
one mapper per shape).  So a scrubbed frame costs one render plus a few array copies,
never a mesh rebuild.

Drawn in canonical axes (X forward, Y left, Z up; the floor is ``z = 0``).  Arrows show
the ground reaction on the body at the centre of pressure, 1 m per body weight (or per
:data:`FALLBACK_N_PER_M` newtons when the subject's mass is unknown).  Analysis results
(skeleton, centre of mass, estimated GRF) come as an
:class:`~gaitlab_ui.analysis_overlay.AnalysisOverlay`, drawn in their own colours.

A second trial's skeleton can be drawn with the trial's own (:meth:`SceneView.set_companion`:
the compared trial, e.g. the source of a resynthesis beside its result), in its own
colour and a little thinner, at the same time of the cursor (both trials' times are read
alike: a resynthesis keeps its source's time base).  It is built like the main skeleton
(bones of the shared unit shapes moved by precomputed matrices), so a frame costs a few
more matrix copies and 10-20 % more render, and nothing at all while there is no companion.
It is opaque: a translucent one doubled the render time of a frame (measured, software GL).
"""

from __future__ import annotations

import math

import numpy as np
import pyvista as pv
from PySide6.QtCore import Signal
from PySide6.QtWidgets import QVBoxLayout, QWidget
from vtkmodules.vtkCommonCore import vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkCommonMath import vtkMatrix4x4
from vtkmodules.vtkRenderingCore import (
    vtkActor,
    vtkActor2D,
    vtkPolyDataMapper,
    vtkTextActor,
    vtkTextProperty,
)
from vtkmodules.vtkRenderingLabel import vtkLabeledDataMapper

from .analysis_overlay import AnalysisOverlay
from .time_cursor import TimeCursor
from .trial_view import TrialView
from .vtk_canvas import VtkCanvas

__all__ = [
    "SceneView",
    "CAMERA_PRESETS",
    "COLOURS",
    "M_PER_BODY_WEIGHT",
    "FALLBACK_N_PER_M",
    "arrow_matrices",
    "segment_matrices",
]

#: Camera presets offered to the user, in menu order.
CAMERA_PRESETS = ("oblique", "sagittal", "frontal", "top", "follow")

#: Arrow length per body weight of force, m.
M_PER_BODY_WEIGHT = 1.0
#: When the mass is unknown: newtons of force per metre of arrow.
FALLBACK_N_PER_M = 1000.0

COLOURS = {
    "background_bottom": "#dfe4ea",
    "background_top": "#fbfcfd",
    "grid": "#b9c1cb",
    "plate_fill": "#d4dde7",
    "plate_edge": "#35506b",
    "marker": "#1c2e4a",
    "trail": "#8c98a6",
    "label": "#1b2631",
    "grf_measured": "#c0392b",
    "grf_estimated": "#138d75",
    "bone": "#d2b48c",
    "joint": "#7d5a2c",
    "com": "#1b2631",
    "companion_bone": "#5b8fd1",
}

#: The companion skeleton's bones are this much thinner than their model's (it overlaps
#: the trial's own, which stays visible inside it).
COMPANION_THINNING = 0.8

_ARROW_WIDTH = 0.5  # m of cross-section per unit of the arrow's geometry


def _unit_perpendiculars(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing each unit row of ``d`` ``(n, 3)`` to a right-handed
    orthonormal basis."""
    ref = np.zeros_like(d)
    ref[:, 0] = 1.0
    near_x = np.abs(d[:, 0]) > 0.9
    ref[near_x] = (0.0, 1.0, 0.0)
    u = np.cross(d, ref)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(d, u)
    return u, v


def arrow_matrices(
    origin: np.ndarray, vector: np.ndarray, length_per_unit: float, width: float
) -> tuple[np.ndarray, np.ndarray]:
    """User matrices placing a unit arrow along +X at ``origin`` along ``vector``.

    origin, vector: ``(n, 3)``.  The arrow's length is ``|vector| * length_per_unit``,
    its cross-section scaled by ``width``.  Returns ``(n, 4, 4)`` matrices and an
    ``(n,)`` mask of the frames where the arrow can be drawn (finite, non-zero).
    """
    origin = np.asarray(origin, dtype=float)
    vector = np.asarray(vector, dtype=float)
    n = vector.shape[0]
    norm = np.linalg.norm(vector, axis=1)
    ok = np.isfinite(norm) & np.all(np.isfinite(origin), axis=1) & (norm > 1e-9)
    d = np.zeros((n, 3))
    d[:, 2] = 1.0
    d[ok] = vector[ok] / norm[ok, None]
    u, v = _unit_perpendiculars(d)
    m = np.zeros((n, 4, 4))
    m[:, :3, 0] = d * (np.where(ok, norm, 0.0) * length_per_unit)[:, None]
    m[:, :3, 1] = u * width
    m[:, :3, 2] = v * width
    m[:, :3, 3] = np.where(ok[:, None], origin, 0.0)
    m[:, 3, 3] = 1.0
    return m, ok


def segment_matrices(
    start: np.ndarray, end: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """User matrices stretching a unit cylinder (x from 0 to 1, radius 1) from ``start``
    to ``end`` (``(n, 3)`` each) with ``radius``; returns matrices and a drawable mask."""
    return arrow_matrices(start, np.asarray(end) - np.asarray(start), 1.0, radius)


def _mean_valid(points: np.ndarray) -> np.ndarray:
    """Per-frame centroid of the finite points of ``(n, k, 3)``; NaN for empty frames."""
    valid = np.all(np.isfinite(points), axis=2)
    count = valid.sum(axis=1)
    total = np.where(valid[..., None], points, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / count[:, None]


def _verts(indices: np.ndarray) -> np.ndarray:
    """VTK vertex cells (``[1, i, 1, j, ...]``) for ``indices``."""
    cells = np.empty((indices.size, 2), dtype=np.int64)
    cells[:, 0] = 1
    cells[:, 1] = indices
    return cells.ravel()


def _unit_shapes() -> dict[str, pv.PolyData]:
    """The unit shapes every arrow and bone is drawn from (along +X, normals computed)."""
    arrow = pv.Arrow(start=(0, 0, 0), direction=(1, 0, 0), tip_length=0.18,
                     tip_radius=0.05, shaft_radius=0.02, shaft_resolution=16,
                     tip_resolution=16)
    cyl = pv.Cylinder(center=(0.5, 0, 0), direction=(1, 0, 0), radius=1.0, height=1.0,
                      resolution=16)
    thin = pv.Cylinder(center=(0.5, 0, 0), direction=(1, 0, 0), radius=1.0, height=1.0,
                       resolution=8)
    # x from 0 to 1, radius 1 across: stretched like a cylinder, it spans two points
    ellipsoid = pv.Sphere(radius=0.5, center=(0.5, 0, 0), theta_resolution=24,
                          phi_resolution=16)
    ellipsoid.points[:, 1:] *= 2.0
    shapes = (("arrow", arrow), ("cylinder", cyl), ("thin", thin), ("ellipsoid", ellipsoid))
    return {k: v.triangulate().compute_normals(split_vertices=True, progress_bar=False)
            for k, v in shapes}


class _MovingActor:
    """An actor moved by a precomputed user matrix per frame (hidden where invalid)."""

    def __init__(self, actor, matrices: np.ndarray, valid: np.ndarray):
        self.actor = actor
        self.matrices = matrices
        self.valid = valid
        self._vtk = vtkMatrix4x4()
        actor.SetUserMatrix(self._vtk)

    def show_frame(self, i: int) -> None:
        if i < 0 or i >= self.valid.shape[0] or not self.valid[i]:
            self.actor.SetVisibility(False)
            return
        self._vtk.DeepCopy(self.matrices[i].ravel())
        self.actor.SetVisibility(True)
        self.actor.Modified()


class SceneView(QWidget):
    """The 3D view following a :class:`TimeCursor`.

    Attributes useful to callers and tests: :attr:`plotter` (the pyvista off-screen
    plotter, shown by :attr:`canvas`), :attr:`marker_actor` (its mapper's input holds the
    shown marker coordinates), :attr:`grf_actors` (measured arrows, one per plate),
    :attr:`estimated_grf_actors`, :attr:`bone_actors`, :attr:`frame` (the frame shown).
    """

    #: the frame the view now shows
    frame_shown = Signal(int)

    def __init__(self, cursor: TimeCursor, parent: QWidget | None = None):
        super().__init__(parent)
        self.cursor = cursor
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        # drawn off screen and painted as an image: see vtk_canvas for why
        self.canvas = VtkCanvas(self)
        self.plotter = self.canvas.plotter
        layout.addWidget(self.canvas)
        self._user_camera = False  # the user moved the camera since the last preset
        self.canvas.camera_moved.connect(self._on_user_camera)
        self.canvas.resized.connect(self._on_resized)
        self.plotter.set_background(COLOURS["background_bottom"], top=COLOURS["background_top"])
        self.plotter.add_axes(interactive=False, line_width=2, labels_off=False)
        self.view: TrialView | None = None
        self.frame = 0
        self.labels_visible = False
        self.trails_visible = False
        self.trail_frames = 30
        self.camera_preset = "oblique"
        # one mapper per unit shape, shared by every arrow and bone actor (each actor has
        # its own colour and matrix): adding one costs ~0.2 ms instead of ~8 (add_mesh)
        self._mappers: dict[str, vtkPolyDataMapper] = {}
        for name, shape in _unit_shapes().items():
            m = vtkPolyDataMapper()
            m.SetInputData(shape)
            m.ScalarVisibilityOff()
            self._mappers[name] = m
        self._clear_state()
        self.cursor.time_changed.connect(self._on_time)

    # ------------------------------------------------------------------ building

    def _on_user_camera(self) -> None:
        self._user_camera = True

    def _on_resized(self, _w: int, _h: int) -> None:
        # a preset frames the trial for the view's shape: frame it again, unless the user
        # has placed the camera
        if not self._user_camera:
            self.set_camera_preset(self.camera_preset, render=False)

    def _clear_state(self) -> None:
        self.marker_actor = None
        self.marker_mesh: pv.PolyData | None = None
        self.trail_mesh: pv.PolyData | None = None
        self.trail_actor = None
        self.label_actor: vtkActor2D | None = None
        self._label_data: vtkPolyData | None = None
        self.grf_actors: list = []
        self.estimated_grf_actors: list = []
        self.bone_actors: list = []
        self.joint_mesh: pv.PolyData | None = None
        self.com_actors: list = []
        self.companion: AnalysisOverlay | None = None
        self.companion_name = ""
        self.companion_bone_actors: list = []
        self._companion_moving: list[_MovingActor] = []
        self._moving: list[_MovingActor] = []
        self._overlay_moving: list[_MovingActor] = []
        self._overlay_actors: list = []
        self._valid_mask: np.ndarray | None = None
        self._centroid: np.ndarray | None = None
        self._info_actor: vtkTextActor | None = None
        self._time_actor: vtkTextActor | None = None
        self._text_actors: list = []
        self._static_label_data: list[vtkPolyData] = []
        self._legend_actors: list[vtkTextActor] = []
        self.plate_label_actor: vtkActor2D | None = None
        self._extent = (np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.8]))

    def set_trial(self, view: TrialView | None) -> None:
        """Show ``view`` (None: an empty lab); builds every actor for the trial once."""
        p = self.plotter
        # the companion stays while the same trial is rebuilt (e.g. its mass became known)
        same = view is not None and self.view is not None and view.trial_id == \
            self.view.trial_id and view.trial_id is not None
        companion = (self.companion, self.companion_name) if same else (None, "")
        p.clear_actors()
        p.renderer.RemoveAllViewProps()  # the text and label actors added directly
        self._clear_state()
        self.view = view
        self._build_floor(view)
        if view is not None:
            self._build_plates(view)
            self._build_markers(view)
            self._build_grf(view)
            self._build_info(view)
            if view.overlay is not None:
                self._build_overlay(view.overlay)
            if companion[0] is not None:
                self._build_companion(*companion)
        self._update_legend()
        self.set_camera_preset(self.camera_preset, render=False)
        self.frame = -1
        self._show_time(self.cursor.time)
        self.render_now()

    def set_overlay(self, overlay: AnalysisOverlay | None) -> None:
        """Attach (or remove) analysis results without rebuilding the capture's actors."""
        if self.view is None:
            return
        for a in self._overlay_actors:
            self.plotter.remove_actor(a, render=False)
            self.plotter.renderer.RemoveActor(a)  # the shared-shape actors pyvista never saw
        self._overlay_actors, self._overlay_moving = [], []
        self.estimated_grf_actors, self.bone_actors, self.com_actors = [], [], []
        self.joint_mesh = None
        self.view = self.view.with_overlay(overlay)
        if overlay is not None:
            self._build_overlay(overlay)
        self._update_legend()
        self._show_time(self.cursor.time, force=True)
        self.request_render()

    def set_companion(self, overlay: AnalysisOverlay | None, name: str = "") -> None:
        """Draw (or remove, None) a second trial's skeleton with the open trial's.

        overlay: that trial's analysis overlay (its ``joint_centres`` and ``bones`` are
        drawn; nothing else), on its own time base, read at the cursor's time and hidden
        outside it.  name: the trial's name, for the legend.  Kept until another trial is
        opened or it is removed.
        """
        for a in self.companion_bone_actors:
            self.plotter.renderer.RemoveActor(a)
        self.companion_bone_actors, self._companion_moving = [], []
        self.companion, self.companion_name = None, ""
        if self.view is not None and overlay is not None and overlay.has_skeleton:
            self._build_companion(overlay, name)
        self._update_legend()
        self._show_time(self.cursor.time, force=True)
        self.request_render()

    def _build_companion(self, ov: AnalysisOverlay, name: str) -> None:
        self.companion, self.companion_name = ov, name
        jc = ov.joint_centres
        for b in ov.bones:
            a, z = jc[:, b.proximal], jc[:, b.distal]
            if b.start:
                a = a + b.start * (z - a)
            mats, ok = segment_matrices(a, z, COMPANION_THINNING * b.radius_m)
            actor = self._shape_actor(b.shape if b.shape in self._mappers else "cylinder",
                                      COLOURS["companion_bone"])
            self.companion_bone_actors.append(actor)
            self._companion_moving.append(_MovingActor(actor, mats, ok))

    @property
    def skeleton_count(self) -> int:
        """How many skeletons are drawn: the trial's own, and the companion's."""
        return int(bool(self.bone_actors)) + int(bool(self.companion_bone_actors))

    def _scene_extent(self, view: TrialView | None) -> tuple[np.ndarray, np.ndarray]:
        pts = []
        if view is not None and view.n_frames and view.n_markers:
            flat = view.positions.reshape(-1, 3)
            flat = flat[np.all(np.isfinite(flat), axis=1)]
            if flat.size:
                pts += [flat.min(axis=0), flat.max(axis=0)]
        if view is not None:
            for pl in view.plates:
                c = pl.corners[np.all(np.isfinite(pl.corners), axis=1)]
                if c.size:
                    pts += [c.min(axis=0), c.max(axis=0)]
                cop = pl.cop[np.all(np.isfinite(pl.cop), axis=1)]
                if cop.size:
                    pts += [cop.min(axis=0), cop.max(axis=0)]
        if not pts:
            return np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.8])
        a = np.vstack(pts)
        lo, hi = a.min(axis=0), a.max(axis=0)
        lo[2], hi[2] = 0.0, max(hi[2], 1.0)
        return lo, hi

    def _build_floor(self, view: TrialView | None) -> None:
        lo, hi = self._scene_extent(view)
        self._extent = (lo, hi)
        step = 0.5
        x0, x1 = math.floor(lo[0] / step - 1) * step, math.ceil(hi[0] / step + 1) * step
        y0, y1 = math.floor(lo[1] / step - 1) * step, math.ceil(hi[1] / step + 1) * step
        xs = np.arange(x0, x1 + step / 2, step)
        ys = np.arange(y0, y1 + step / 2, step)
        pts, lines = [], []
        for x in xs:
            pts += [(x, y0, 0.0), (x, y1, 0.0)]
        for y in ys:
            pts += [(x0, y, 0.0), (x1, y, 0.0)]
        n = len(pts) // 2
        lines = np.column_stack([np.full(n, 2), 2 * np.arange(n), 2 * np.arange(n) + 1]).ravel()
        grid = pv.PolyData(np.array(pts, dtype=float), lines=lines)
        self.plotter.add_mesh(grid, color=COLOURS["grid"], line_width=1, pickable=False,
                              name="floor", render=False, lighting=False)

    def _build_plates(self, view: TrialView) -> None:
        centres, names = [], []
        for pl in view.plates:
            c = pl.corners
            if not np.all(np.isfinite(c)):
                continue  # a virtual plate (ground-reaction file): nothing to outline
            c = c.copy()
            c[:, 2] = np.maximum(c[:, 2], 0.0) + 0.001  # just above the grid
            face = pv.PolyData(c, faces=[4, 0, 1, 2, 3])
            self.plotter.add_mesh(face, color=COLOURS["plate_fill"], render=False,
                                  name=f"plate{pl.index}", lighting=False, pickable=False)
            edge = pv.PolyData(c + (0, 0, 0.001), lines=[5, 0, 1, 2, 3, 0])
            self.plotter.add_mesh(edge, color=COLOURS["plate_edge"], line_width=2,
                                  render=False, name=f"plate{pl.index}-edge", lighting=False)
            centres.append(c.mean(axis=0))
            names.append(str(pl.index + 1))
        if centres:
            self.plate_label_actor = self._label_actor(np.array(centres), names,
                                                       COLOURS["plate_edge"], 12)

    def _label_actor(self, points: np.ndarray, texts: list[str], colour: str,
                     size: int) -> vtkActor2D:
        """Static 2D labels at 3D ``points`` (a labeled-data mapper: cheap to render)."""
        data = vtkPolyData()
        self._set_labels(data, points, texts)
        actor = self._make_label_actor(data, colour, size)
        self._static_label_data.append(data)  # the mapper does not own its input
        return actor

    @staticmethod
    def _set_labels(data: vtkPolyData, points: np.ndarray, texts: list[str]) -> None:
        pts = pv.PolyData(np.asarray(points, dtype=float)) if len(texts) else pv.PolyData()
        names = vtkStringArray()
        names.SetName("labels")
        for t in texts:
            names.InsertNextValue(t)
        data.SetPoints(pts.GetPoints())
        data.GetPointData().Initialize()
        data.GetPointData().AddArray(names)
        data.Modified()

    def _make_label_actor(self, data: vtkPolyData, colour: str, size: int) -> vtkActor2D:
        mapper = vtkLabeledDataMapper()
        mapper.SetInputData(data)
        mapper.SetLabelModeToLabelFieldData()
        mapper.SetFieldDataName("labels")
        tp: vtkTextProperty = mapper.GetLabelTextProperty()
        tp.SetFontSize(size)
        tp.SetColor(pv.Color(colour).float_rgb)
        tp.SetShadow(False)
        tp.SetBold(False)
        tp.SetJustificationToLeft()
        actor = vtkActor2D()
        actor.SetMapper(mapper)
        self.plotter.renderer.AddViewProp(actor)
        return actor

    def _build_markers(self, view: TrialView) -> None:
        if not (view.n_frames and view.n_markers):
            return
        self._centroid = _mean_valid(view.positions)
        self.marker_mesh = pv.PolyData(np.zeros((view.n_markers, 3), dtype=np.float32))
        self.marker_actor = self.plotter.add_mesh(
            self.marker_mesh, color=COLOURS["marker"], point_size=9,
            render_points_as_spheres=True, name="markers", render=False,
        )
        self._valid_mask = None
        # labels: a small point set of the visible markers, filled only while shown
        self._label_data = vtkPolyData()
        self.label_actor = self._make_label_actor(self._label_data, COLOURS["label"], 11)
        self.label_actor.SetVisibility(self.labels_visible)
        # trails: the last `trail_frames` frames of every marker
        k = max(int(self.trail_frames), 1)
        self.trail_mesh = pv.PolyData(np.zeros((k * view.n_markers, 3), dtype=np.float32))
        self.trail_actor = self.plotter.add_mesh(
            self.trail_mesh, color=COLOURS["trail"], point_size=3, name="trails",
            render=False, lighting=False,
        )
        self.trail_actor.SetVisibility(self.trails_visible)

    def _arrow_scale(self, view: TrialView) -> float:
        """Metres of arrow per newton."""
        bw = view.body_weight_n
        return M_PER_BODY_WEIGHT / bw if bw else 1.0 / FALLBACK_N_PER_M

    def _shape_actor(self, shape: str, colour: str) -> vtkActor:
        """An actor of a shared unit shape, in ``colour``, smooth-shaded."""
        actor = vtkActor()
        actor.SetMapper(self._mappers[shape])
        prop = actor.GetProperty()
        prop.SetColor(pv.Color(colour).float_rgb)
        prop.SetInterpolationToPhong()
        self.plotter.renderer.AddActor(actor)
        return actor

    def _build_grf(self, view: TrialView) -> None:
        scale = self._arrow_scale(view)
        n = view.n_frames
        for pl in view.plates:
            if n:
                s = pl.sample_at_frame
                has = s >= 0
                si = np.where(has, s, 0)
                force, cop = pl.force[si], pl.cop[si]
                loaded = pl.loaded[si] & has
            else:  # no marker frames: follow the plate's own samples
                force, cop, loaded = pl.force, pl.cop, pl.loaded
            mats, ok = arrow_matrices(cop, force, scale, _ARROW_WIDTH)
            actor = self._shape_actor("arrow", COLOURS["grf_measured"])
            self.grf_actors.append(actor)
            self._moving.append(_MovingActor(actor, mats, ok & loaded))

    def _build_overlay(self, ov: AnalysisOverlay) -> None:
        """Skeleton, joint centres, centre of mass and estimated GRF (analysis results)."""
        view = self.view
        assert view is not None
        scale = self._arrow_scale(view)
        for est in ov.estimated_grf:
            mats, ok = arrow_matrices(est.cop, est.force, scale, _ARROW_WIDTH)
            actor = self._shape_actor("arrow", COLOURS["grf_estimated"])
            self.estimated_grf_actors.append(actor)
            self._overlay_actors.append(actor)
            self._overlay_moving.append(_MovingActor(actor, mats, ok))
        if ov.joint_centres is not None:
            jc = ov.joint_centres
            for b in ov.bones:
                a, z = jc[:, b.proximal], jc[:, b.distal]
                if b.start:
                    a = a + b.start * (z - a)
                mats, ok = segment_matrices(a, z, b.radius_m)
                actor = self._shape_actor(
                    b.shape if b.shape in self._mappers else "cylinder", COLOURS["bone"])
                self.bone_actors.append(actor)
                self._overlay_actors.append(actor)
                self._overlay_moving.append(_MovingActor(actor, mats, ok))
            self.joint_mesh = pv.PolyData(np.zeros((jc.shape[1], 3), dtype=np.float32))
            actor = self.plotter.add_mesh(self.joint_mesh, color=COLOURS["joint"],
                                          point_size=12, render_points_as_spheres=True,
                                          name="joints", render=False)
            self._overlay_actors.append(actor)
        if ov.com is not None:
            com = np.asarray(ov.com, dtype=float)
            n = com.shape[0]
            eye = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
            ok = np.all(np.isfinite(com), axis=1)
            sphere_m = eye.copy()
            sphere_m[:, :3, 3] = np.where(ok[:, None], com, 0.0)
            ground = com.copy()
            ground[:, 2] = 0.002
            ground_m = eye.copy()
            ground_m[:, :3, 3] = np.where(ok[:, None], ground, 0.0)
            sphere = self.plotter.add_mesh(pv.Sphere(radius=0.035), color=COLOURS["com"],
                                           render=False, name="com", smooth_shading=True)
            disc = self.plotter.add_mesh(pv.Disc(inner=0.0, outer=0.04, c_res=24),
                                         color=COLOURS["com"], render=False, name="com-ground",
                                         lighting=False)
            mats, okl = segment_matrices(ground, com, 0.003)
            line = self._shape_actor("thin", COLOURS["com"])
            self.com_actors = [sphere, disc, line]
            self._overlay_actors += self.com_actors
            self._overlay_moving += [_MovingActor(sphere, sphere_m, ok),
                                     _MovingActor(disc, ground_m, ok),
                                     _MovingActor(line, mats, okl)]

    def _build_info(self, view: TrialView) -> None:
        bw = view.body_weight_n
        if bw:
            scale = f"GRF arrows: 1 m = 1 body weight ({bw:.0f} N)"
        else:
            scale = f"GRF arrows: 1 m = {FALLBACK_N_PER_M:.0f} N (mass unknown)"
        axes = "canonical axes (X forward, Y left, Z up)" if view.canonical else \
            "original lab axes (orientation unknown)"
        text = f"{view.name}\n{scale}\n{axes}"
        # plain text actors: a corner annotation re-lays its text out at every render,
        # which cost more than the rest of the scene together (measured)
        self._info_actor = self._text_actor(text, (0.008, 0.992), top=True, size=12)
        self._time_actor = self._text_actor("", (0.992, 0.008), right=True, size=14)

    def _update_legend(self) -> None:
        """The colours' key, top right: what is drawn now (measured and estimated GRF,
        skeleton, centre of mass)."""
        for a in self._legend_actors:
            self.plotter.renderer.RemoveViewProp(a)
            if a in self._text_actors:
                self._text_actors.remove(a)
        self._legend_actors = []
        entries = []
        if self.grf_actors:
            entries.append(("measured GRF (plates)", COLOURS["grf_measured"]))
        if self.estimated_grf_actors:
            entries.append(("estimated GRF (kinematics)", COLOURS["grf_estimated"]))
        if self.bone_actors:
            entries.append(("skeleton: model segments, joint centres", COLOURS["joint"]))
        if self.com_actors:
            entries.append(("centre of mass, its ground projection", COLOURS["com"]))
        if self.companion_bone_actors:
            entries.append((f"compared: {self.companion_name or 'second trial'} (skeleton)",
                            COLOURS["companion_bone"]))
        for k, (text, colour) in enumerate(entries):
            a = self._text_actor(text, (0.992, 0.992 - 0.032 * k), top=True, right=True,
                                 size=12)
            a.GetTextProperty().SetColor(pv.Color(colour).float_rgb)
            a.GetTextProperty().SetBold(True)
            self._legend_actors.append(a)

    def _text_actor(self, text: str, where: tuple[float, float], *, top: bool = False,
                    right: bool = False, size: int = 12) -> vtkTextActor:
        actor = vtkTextActor()
        actor.SetInput(text)
        coord = actor.GetPositionCoordinate()
        coord.SetCoordinateSystemToNormalizedViewport()
        coord.SetValue(*where)
        tp = actor.GetTextProperty()
        tp.SetFontSize(size)
        tp.SetColor(pv.Color(COLOURS["label"]).float_rgb)
        tp.SetShadow(False)
        if top:
            tp.SetVerticalJustificationToTop()
        if right:
            tp.SetJustificationToRight()
        self.plotter.renderer.AddViewProp(actor)
        self._text_actors.append(actor)
        return actor

    # ------------------------------------------------------------------ per frame

    def _on_time(self, t: float) -> None:
        self._show_time(t)
        self.request_render()

    def _show_time(self, t: float, *, force: bool = False) -> None:
        view = self.view
        if view is None:
            return
        if view.n_frames:
            i = self.cursor.frame(t)
        else:
            p0 = view.plates[0] if view.plates else None
            i = 0 if p0 is None else int(np.clip(round((t - p0.time[0]) * p0.rate_hz), 0,
                                                 p0.time.size - 1))
        if i != self.frame or force:
            self._show_frame(i)
        ov = view.overlay
        if ov is not None:
            j = ov.frame_at(t)
            for m in self._overlay_moving:
                m.show_frame(j)
            if self.joint_mesh is not None and ov.joint_centres is not None:
                jc = ov.joint_centres[j]
                self.joint_mesh.points[:] = np.nan_to_num(jc)
                self.joint_mesh.Modified()
        comp = self.companion
        if comp is not None:
            self._show_companion(comp, t)
        if self._time_actor is not None:
            n = view.n_frames
            frame_txt = f"frame {i + 1}/{n}   " if n else ""
            self._time_actor.SetInput(f"{frame_txt}t = {t:.3f} s")

    def _show_companion(self, comp: AnalysisOverlay, t: float) -> None:
        """The companion skeleton at time ``t``: its nearest frame, hidden outside its
        span (half a frame of slack at each end)."""
        n = comp.n_frames
        half = 0.5 * float(comp.time[-1] - comp.time[0]) / (n - 1) if n > 1 else 0.0
        inside = n and comp.time[0] - half <= t <= comp.time[-1] + half
        j = comp.frame_at(t) if inside else -1
        for m in self._companion_moving:
            m.show_frame(j)

    def _show_frame(self, i: int) -> None:
        view = self.view
        assert view is not None
        self.frame = i
        if self.marker_mesh is not None:
            pos = view.positions[i]
            valid = np.all(np.isfinite(pos), axis=1)
            pts = self.marker_mesh.points
            pts[:] = np.where(valid[:, None], pos, 0.0)
            if self._valid_mask is None or not np.array_equal(valid, self._valid_mask):
                # the visible set changed (a gap starts or ends): new vertex list only
                self.marker_mesh.verts = _verts(np.flatnonzero(valid))
                self._valid_mask = valid
            self.marker_mesh.Modified()
            if self.labels_visible:
                self._update_labels(pos, valid)
            if self.trails_visible:
                self._update_trails(i)
        for m in self._moving:
            m.show_frame(i)
        if self.camera_preset == "follow":
            self._follow(i)
        self.frame_shown.emit(i)

    def _update_labels(self, pos: np.ndarray, valid: np.ndarray) -> None:
        assert self.view is not None and self._label_data is not None
        idx = np.flatnonzero(valid)
        self._set_labels(self._label_data, pos[idx].astype(float) + (0.0, 0.0, 0.015),
                         [self.view.labels[k] for k in idx])

    def _update_trails(self, i: int) -> None:
        assert self.view is not None and self.trail_mesh is not None
        k = max(int(self.trail_frames), 1)
        first = max(0, i - k + 1)
        block = self.view.positions[first:i + 1].reshape(-1, 3)
        pts = self.trail_mesh.points
        pts[: block.shape[0]] = np.nan_to_num(block)
        valid = np.all(np.isfinite(block), axis=1)
        self.trail_mesh.verts = _verts(np.flatnonzero(valid))
        self.trail_mesh.Modified()

    def request_render(self) -> None:
        """Render at the next turn of the event loop (many changes, one render)."""
        self.canvas.request_render()

    def render_now(self) -> None:
        """Render immediately (the render itself is the costly part of a frame)."""
        self.canvas.render()

    # ------------------------------------------------------------------ options

    def set_labels_visible(self, on: bool) -> None:
        """Show or hide the marker labels."""
        self.labels_visible = bool(on)
        if self.label_actor is not None:
            self.label_actor.SetVisibility(self.labels_visible)
            if on and self.view is not None and self.view.n_frames:
                pos = self.view.positions[max(self.frame, 0)]
                self._update_labels(pos, np.all(np.isfinite(pos), axis=1))
        self.request_render()

    def set_trails_visible(self, on: bool) -> None:
        """Show or hide the marker trails (the last :attr:`trail_frames` frames)."""
        self.trails_visible = bool(on)
        if self.trail_actor is not None:
            self.trail_actor.SetVisibility(self.trails_visible)
            if on:
                self._update_trails(max(self.frame, 0))
        self.request_render()

    def marker_points(self) -> np.ndarray:
        """The marker coordinates the 3D actor holds now, ``(n_markers, 3)`` m."""
        if self.marker_actor is None:
            return np.zeros((0, 3))
        data = self.marker_actor.GetMapper().GetInput()
        return pv.wrap(data).points.copy()

    # ------------------------------------------------------------------ camera

    #: The direction each preset looks from (from the focus towards the camera) and its
    #: up vector, canonical axes.
    _PRESET_VIEWS = {
        "oblique": ((0.45, -0.8, 0.42), (0.0, 0.0, 1.0)),  # front-right, above
        "sagittal": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),   # from the right side
        "frontal": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),     # from the front
        "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
        "follow": ((0.45, -0.8, 0.3), (0.0, 0.0, 1.0)),     # oblique, close, tracking
    }
    #: The box the follow camera keeps in view around the markers' centroid: a stride
    #: ahead and behind, a body height (m).
    _FOLLOW_BOX = (np.array([-1.3, -0.5, 0.0]), np.array([1.3, 0.5, 2.0]))

    def set_camera_preset(self, name: str, *, render: bool = True) -> None:
        """Move the camera: ``oblique``, ``sagittal`` (from the right), ``frontal`` (from
        the front), ``top``, or ``follow`` (from front-right, close, tracking the markers'
        centroid; the user's rotation and zoom are kept while it tracks).

        The camera looks at the centre of the trial's box (markers over the whole trial,
        plates and centres of pressure; floor to head) from the preset's direction, at
        the distance where every corner of that box is in view.
        """
        if name not in CAMERA_PRESETS:
            raise ValueError(f"camera preset must be one of {CAMERA_PRESETS}, got {name!r}")
        self.camera_preset = name
        self._user_camera = False
        if name == "follow":
            c = self._current_centroid((self._extent[0] + self._extent[1]) / 2)
            lo, hi = self._FOLLOW_BOX[0] + c * (1, 1, 0), self._FOLLOW_BOX[1] + c * (1, 1, 0)
        else:
            lo, hi = self._extent
        focus = (lo + hi) / 2
        if name == "top":
            focus[2] = 0.0
        direction, up = (np.asarray(v, dtype=float) for v in self._PRESET_VIEWS[name])
        direction /= np.linalg.norm(direction)
        cam = self.plotter.camera
        cam.view_angle = 30.0
        dist = self._box_distance(lo, hi, focus, direction, up)
        cam.focal_point = tuple(map(float, focus))
        cam.position = tuple(map(float, focus + direction * dist))
        cam.up = tuple(map(float, up))
        self.plotter.renderer.ResetCameraClippingRange()
        if render:
            self.request_render()

    def _box_distance(self, lo: np.ndarray, hi: np.ndarray, focus: np.ndarray,
                      direction: np.ndarray, up: np.ndarray, margin: float = 1.06) -> float:
        """Distance from ``focus`` along ``direction`` at which the whole box
        ``[lo, hi]`` (m) is inside the view (perspective, the view's aspect), with
        ``margin`` around it."""
        w, h = self.plotter.window_size
        aspect = w / h if h else 1.0
        tv = math.tan(math.radians(self.plotter.camera.view_angle / 2))
        th = tv * aspect
        u = up - np.dot(up, direction) * direction
        u /= np.linalg.norm(u)
        r = np.cross(u, direction)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])], dtype=float)
        q = corners - focus
        along = q @ direction  # towards the camera: nearer corners need more room
        need = np.maximum(along + margin * np.abs(q @ r) / th,
                          along + margin * np.abs(q @ u) / tv)
        return float(max(need.max(), 0.5))

    def _current_centroid(self, default: np.ndarray) -> np.ndarray:
        c = self._centroid
        if c is None or not c.size:
            return default
        i = max(self.frame, 0)
        point = c[min(i, c.shape[0] - 1)]
        if not np.all(np.isfinite(point)):
            return default
        return point.astype(float)

    def _follow(self, i: int) -> None:
        cam = self.plotter.camera
        focus = np.array(cam.focal_point)
        offset = np.array(cam.position) - focus  # keeps the user's own rotation and zoom
        new = self._current_centroid(focus)
        cam.focal_point = tuple(map(float, new))
        cam.position = tuple(map(float, new + offset))
        self.plotter.renderer.ResetCameraClippingRange()

    def close(self) -> bool:  # noqa: D102
        self.canvas.close_plotter()
        return super().close()
