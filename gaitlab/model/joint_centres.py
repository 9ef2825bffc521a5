"""Articular centres from markers, as a marker set defines them.

Input: a capture's markers in gaitlab's canonical frame (X forward, Y left, Z up, m) and
a :class:`~gaitlab.model.markersets.MarkerSet`.  Output: a :class:`CentreSet` holding,
frame by frame, every centre the markers allow (hips, knees, ankles, toes, lumbar, neck,
shoulders, elbows, wrists, head), the anatomical pelvis frame, the segments' axis
references, and what could not be built and why.

Static calibration (``reference=`` the static trial's own :class:`CentreSet`): a landmark
a segment *carries* that the motion lacks (epicondyles and malleoli placed for the static
trial only) is expressed in the segment's technical cluster during the static trial and
rebuilt from the cluster in every motion frame (least-squares rigid fit, Söderkvist &
Wedin 1993; the CAST protocol of Cappozzo et al. 1995).  The pelvis dimensions of the
hip regression then come from the static trial too.

Every computation is vectorised over frames; a frame lacking a landmark gives NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gaitlab.capture.model import Markers
from gaitlab.model import _fit_kernels
from gaitlab.model import _soa as soa
from gaitlab.model.markersets import CentreDef, MarkerSet

__all__ = [
    "LEG_CENTRES",
    "CentreSet",
    "rigid_fit",
    "rigid_fit_many",
    "cluster_reference",
    "pelvis_frame",
    "compute_centres",
]

#: The centres without which the legs cannot be reconstructed.
LEG_CENTRES = ("hip_r", "hip_l", "knee_r", "knee_l", "ankle_r", "ankle_l")

_MARKER_RADIUS_M = 0.007


def _unit(v: np.ndarray) -> np.ndarray:
    """``v / |v|`` of ``(..., 3)`` vectors (the sum written out: numpy's reduction over a
    length-3 axis sums in the same order, in several times the time)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return v / np.sqrt(x * x + y * y + z * z)[..., None]


def _mean_of(points: list[np.ndarray]) -> np.ndarray:
    """``np.mean(np.stack(points), axis=0)``, summed in the same order, without the stack."""
    total = points[0] + points[1] if len(points) > 1 else points[0].copy()
    for q in points[2:]:
        total = total + q
    return total / len(points)


def _nanmedian(x: np.ndarray) -> float:
    """``np.nanmedian`` of 1-D ``x``; when x has no NaN, the middle of its sorted values
    (the same value as ``np.median``, which takes several times as long)."""
    if x.size == 0 or not np.isfinite(x).all():
        return float(np.nanmedian(x))
    s = np.sort(x)
    h = s.size // 2
    return float(s[h] if s.size % 2 else (s[h - 1] + s[h]) / 2.0)


@dataclass(frozen=True, eq=False)
class CentreSet:
    """Articular centres and pelvis frame of one trial, canonical axes, metres.

    centres: name -> ``(n, 3)``; methods: name -> how it was built (one line).
    landmarks: landmark -> ``(n, 3)``, as bound in the capture or rebuilt from a cluster.
    pelvis_rotation: ``(n, 3, 3)``, columns = pelvis axes (x forwards, y up, z right)
        in canonical axes; pelvis_origin: ``(n, 3)``, midway between the ASIS.
    pelvis_width_m / pelvis_depth_m: inter-ASIS distance and ASIS-to-sacrum depth used.
    right_refs / long_refs: segment -> ``(n, 3)`` vectors (pointing to the subject's
        right / along the foot from heel to toe), not normalised; long_origins: segment
        -> ``(n, 3)`` the point a long reference starts from (the heel).
    foot_pitch: foot -> (angle in rad by which its long reference points below the sole,
        how it was found); raw_foot_pitch: a static trial's uncorrected angles.
    missing: centre -> the landmarks it lacked (for centres that could not be built).
    calibrated: landmark -> the segment cluster it was rebuilt from (static calibration).
    clusters: (a static trial) segment -> (cluster markers, their reference shape
        ``(m, 3)``, carried landmark -> its coordinates ``(3,)`` in that reference).
    bound: landmark -> capture label.  notes: assumptions and decisions, for reports.
    """

    rate_hz: float
    n_frames: int
    centres: dict[str, np.ndarray]
    methods: dict[str, str]
    landmarks: dict[str, np.ndarray]
    pelvis_rotation: np.ndarray
    pelvis_origin: np.ndarray
    pelvis_width_m: float
    pelvis_depth_m: float
    right_refs: dict[str, np.ndarray]
    long_refs: dict[str, np.ndarray]
    missing: dict[str, tuple[str, ...]]
    long_origins: dict[str, np.ndarray] = field(default_factory=dict)
    foot_pitch: dict[str, tuple[float, str]] = field(default_factory=dict)
    raw_foot_pitch: dict[str, float] = field(default_factory=dict)
    calibrated: dict[str, str] = field(default_factory=dict)
    clusters: dict[str, tuple[tuple[str, ...], np.ndarray, dict[str, np.ndarray]]] = field(
        default_factory=dict)
    bound: dict[str, str] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def has(self, name: str) -> bool:
        """True when centre ``name`` was built (it may still be NaN in some frames)."""
        return name in self.centres

    def missing_leg_landmarks(self) -> dict[str, tuple[str, ...]]:
        """For every leg centre that could not be built, the landmarks it lacked."""
        return {c: self.missing.get(c, ("(no definition in the marker set)",))
                for c in LEG_CENTRES if c not in self.centres}


# --------------------------------------------------------------------------- rigid fits
# Components first (``(3, markers, frames)``, see gaitlab.model._soa), the fit itself
# compiled (gaitlab.model._fit_kernels).


def rigid_fit(local: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform of a cluster, per frame (weighted, Horn 1987).

    local: ``(m, 3)`` the cluster's reference coordinates; observed: ``(n, m, 3)`` with NaN
    for unseen markers.  Returns ``R (n, 3, 3)``, ``t (n, 3)`` with
    ``observed ~ R @ local + t``; NaN in frames with fewer than three markers seen or
    with (nearly) collinear ones.
    """
    return rigid_fit_many([(local, observed)])[0]


def rigid_fit_many(pairs: list[tuple[np.ndarray, np.ndarray]]
                   ) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`rigid_fit` of several clusters ``[(local (m, 3), observed (n, m, 3)), ...]``
    in one vectorised solve (clusters padded to the largest with unseen markers, which
    weigh nothing); the same results, one ``(R, t)`` per cluster."""
    if not pairs:
        return []
    width = max(np.shape(loc)[0] for loc, _ in pairs)
    total = sum(o.shape[0] for _, o in pairs)
    # components first: (3, markers, frames of every cluster one after the other)
    loc_all = np.zeros((3, width, total))
    obs_all = np.full((3, width, total), np.nan)
    i = 0
    for loc, o in pairs:
        n, m = o.shape[0], np.shape(loc)[0]
        loc_all[:, :m, i:i + n] = np.asarray(loc, dtype=float).T[:, :, None]
        obs_all[:, :m, i:i + n] = np.transpose(o, (2, 1, 0))
        i += n
    r, t = _rigid_fit_soa(loc_all, obs_all)
    r, t = soa.frames_matrices(r), soa.frames_vectors(t)
    out, i = [], 0
    for _, o in pairs:
        out.append((r[i:i + o.shape[0]], t[i:i + o.shape[0]]))
        i += o.shape[0]
    return out


def _fit_and_carry(jobs: list[tuple[np.ndarray, list[np.ndarray], np.ndarray]]
                   ) -> list[np.ndarray]:
    """Landmarks carried by clusters: for each ``(local (m, 3), observed [m x (n, 3)],
    carried (w, 3))``, the rigid fit of the cluster (one solve for every cluster, as
    :func:`rigid_fit_many`) applied to its carried points, ``(w, n, 3)``."""
    if not jobs:
        return []
    width = max(loc.shape[0] for loc, _, _ in jobs)
    total = sum(obs[0].shape[0] for _, obs, _ in jobs)
    loc_all = np.zeros((3, width, total))
    obs_all = np.full((3, width, total), np.nan)
    i = 0
    for loc, obs, _ in jobs:
        n = obs[0].shape[0]
        loc_all[:, :loc.shape[0], i:i + n] = loc.T[:, :, None]
        for j, o in enumerate(obs):
            obs_all[:, j, i:i + n] = o.T
        i += n
    r, t = _rigid_fit_soa(loc_all, obs_all)
    out, i = [], 0
    for _, obs, pts in jobs:
        n = obs[0].shape[0]
        out.append(_fit_kernels.carry(r, t, i, n, np.ascontiguousarray(pts, dtype=float)))
        i += n
    return out


#: Frames solved per block by the rigid fit (Newton's iterations are shared in a block).
_FIT_BLOCK = 2048


def _rigid_fit_soa(local: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rigid_fit` components first: ``local``, ``observed`` ``(3, m, n)``; returns
    ``R (3, 3, n)``, ``t (3, n)``."""
    local = np.ascontiguousarray(local, dtype=float)
    observed = np.ascontiguousarray(observed, dtype=float)
    n = observed.shape[2]
    r = np.empty((3, 3, n))
    t = np.empty((3, n))
    for i in range(0, n, _FIT_BLOCK):
        _fit_kernels.rigid_fit_block(local, observed, i, min(i + _FIT_BLOCK, n), r, t)
    return r, t


def cluster_reference(observed: np.ndarray, iterations: int = 2) -> np.ndarray | None:
    """Reference shape ``(m, 3)`` of a cluster seen over ``(n, m, 3)`` frames.

    Starts from the first frame where every marker is seen and refines by averaging the
    frames mapped back into the reference (generalised Procrustes); None when no frame
    shows all markers.
    """
    full = np.flatnonzero(np.all(np.isfinite(observed), axis=(1, 2)))
    if full.size == 0:
        return None
    ref = observed[full[0]] - observed[full[0]].mean(axis=0)
    for _ in range(iterations):
        r, t = rigid_fit(ref, observed)
        back = np.einsum("nji,nmj->nmi", r, observed - t[:, None, :])
        ref = np.nanmean(back[full], axis=0)
        ref = ref - ref.mean(axis=0)
    return ref


# --------------------------------------------------------------------------- pelvis
def pelvis_frame(
    right_asis: np.ndarray, left_asis: np.ndarray, posterior: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ISB pelvis frame (Wu et al. 2002): rotation ``(n, 3, 3)`` and origin ``(n, 3)``.

    z from the left to the right ASIS, x forwards in the ASIS-sacrum plane, y = z × x
    (up); origin midway between the ASIS.  Columns of the rotation are x, y, z.
    """
    z = _unit(right_asis - left_asis)
    origin = 0.5 * (right_asis + left_asis)
    fwd = origin - posterior
    x = _unit(fwd - np.sum(fwd * z, axis=-1, keepdims=True) * z)
    y = np.empty_like(z)  # z x x (np.cross takes several times as long on (n, 3))
    y[:, 0] = z[:, 1] * x[:, 2] - z[:, 2] * x[:, 1]
    y[:, 1] = z[:, 2] * x[:, 0] - z[:, 0] * x[:, 2]
    y[:, 2] = z[:, 0] * x[:, 1] - z[:, 1] * x[:, 0]
    return np.stack([x, y, z], axis=-1), origin


# --------------------------------------------------------------------------- builder
class _Builder:
    def __init__(self, ms: MarkerSet, markers: Markers, reference: CentreSet | None):
        self.ms = ms
        self.n = markers.n_frames
        self.rate = markers.rate_hz
        self.reference = reference
        self.bound = ms.bind(markers.labels)
        # every bound landmark in one gather (a copy), then one (n, 3) view each
        keys = list(self.bound)
        labels = markers.labels
        first = dict(zip(reversed(labels), range(len(labels) - 1, -1, -1), strict=True))
        cols = [first[self.bound[k]] for k in keys]  # markers.index: a repeated label's first
        block = np.take(markers.positions.transpose(1, 0, 2), cols, axis=0)  # (k, n, 3)
        # seen: all three coordinates finite (their sum) in some frame
        seen = np.isfinite(block[..., 0] + block[..., 1] + block[..., 2]).any(axis=1)
        self.lm: dict[str, np.ndarray] = {k: block[j] for j, k in enumerate(keys) if seen[j]}
        self.centres: dict[str, np.ndarray] = {}
        self.methods: dict[str, str] = {}
        self.missing: dict[str, tuple[str, ...]] = {}
        self.calibrated: dict[str, str] = {}
        self.clusters: dict[str, tuple[tuple[str, ...], np.ndarray, dict[str, np.ndarray]]] = {}
        self.notes: list[str] = []
        self.widths: dict[tuple[str, str], float] = {}

    # points: landmarks or centres
    def point(self, name: str) -> np.ndarray | None:
        if name in self.centres:
            return self.centres[name]
        return self.lm.get(name)

    def lacking(self, names) -> list[str]:
        return [p for p in names if self.point(p) is None]

    # -- static calibration --------------------------------------------------------
    def cluster_calibration(self) -> None:
        """Static trial: each cluster's shape and its carried landmarks in that shape."""
        jobs = []
        for seg in self.ms.segments.values():
            names = tuple(c for c in seg.cluster if c in self.lm)
            if len(names) < 3:
                continue
            obs = np.stack([self.lm[c] for c in names], axis=1)
            local = np.nanmean(obs, axis=0)
            local = local - local.mean(axis=0)
            jobs.append((seg, names, local, obs))
        # every cluster's fit in one vectorised solve
        fits = rigid_fit_many([(local, obs) for _, _, local, obs in jobs])
        for (seg, names, local, _), (r, t) in zip(jobs, fits, strict=True):
            carried: dict[str, np.ndarray] = {}
            flat = f"{seg.name}_FLAT"
            for c in (*seg.carries, flat):
                if c in self.lm:
                    loc = np.nanmean(np.einsum("nji,nj->ni", r, self.lm[c] - t), axis=0)
                    if np.isfinite(loc).all():
                        carried[c] = loc
            self.clusters[seg.name] = (names, local, carried)

    def calibrate(self) -> None:
        """Rebuild the landmarks the motion lacks from the static trial's clusters."""
        ref = self.reference
        if ref is None:
            return
        # The clusters' fits are solved together (one vectorised solve); a cluster that
        # uses a landmark rebuilt by an earlier one waits for that landmark.
        pending: list[tuple[str, np.ndarray, list[np.ndarray], list[str], dict]] = []
        rebuilt: set[str] = set()

        def flush() -> None:
            rebuilt_lm = _fit_and_carry([(loc, obs, np.array([carried[c] for c in wanted]))
                                         for _, loc, obs, wanted, carried in pending])
            for (seg_name, _, _, wanted, _), block in zip(pending, rebuilt_lm, strict=True):
                for i, c in enumerate(wanted):
                    self.lm[c] = block[i]
                    self.calibrated[c] = seg_name
            pending.clear()
            rebuilt.clear()

        for seg in self.ms.segments.values():
            if seg.name not in ref.clusters:
                continue
            names, local, carried = ref.clusters[seg.name]
            wanted = [c for c in carried if c not in self.lm and c not in rebuilt]
            if not wanted:
                continue
            if rebuilt.intersection(names):
                flush()
            use = [k for k, c in enumerate(names) if c in self.lm]
            if len(use) < 3:
                self.notes.append(
                    f"{', '.join(w for w in wanted if not w.endswith('_FLAT'))}: not "
                    f"rebuilt, the {seg.name} cluster has fewer than three markers seen")
                continue
            obs = [self.lm[names[k]] for k in use]
            pending.append((seg.name, local[use], obs, wanted, carried))
            rebuilt.update(wanted)
        flush()
        if self.calibrated:
            by_seg: dict[str, list[str]] = {}
            for c, s in self.calibrated.items():
                by_seg.setdefault(s, []).append(c)
            self.notes.append(
                "static calibration: " + "; ".join(
                    f"{', '.join(v)} rebuilt from the {k} cluster" for k, v in by_seg.items()
                )
            )

    def flatten_feet(self) -> None:
        """Static trial: add the floor-parallel toe point ``<foot>_FLAT`` of every foot.

        In quiet standing the sole is flat on the floor, so the static trial's heel-to-toe
        direction with its vertical part removed is the sole's direction (Plug-in Gait's
        "foot flat" static calibration); :meth:`calibrate` carries the point into the
        motion with the foot cluster.
        """
        for seg in self.ms.segments.values():
            if seg.long is None or self.lacking(seg.long):
                continue
            heel, toe = self.point(seg.long[0]), self.point(seg.long[1])
            v = toe - heel
            v[:, 2] = 0.0  # canonical z is up: drop the vertical part
            self.lm[f"{seg.name}_FLAT"] = heel + v
        self.notes.append("static trial: feet taken flat on the floor (heel-to-toe line "
                          "made floor-parallel)")

    # -- pelvis ----------------------------------------------------------------------
    def pelvis(self) -> None:
        p = self.ms.pelvis
        ra, la = self.point(p.get("right_asis", "")), self.point(p.get("left_asis", ""))
        post_names = list(p.get("posterior", []))
        posts = [self.point(q) for q in post_names]
        posterior = None
        if post_names and all(q is not None for q in posts):
            posterior = _mean_of(posts)
        pair = list(p.get("posterior_pair", []))
        if posterior is None and pair and not self.lacking(pair):
            posterior = 0.5 * (self.point(pair[0]) + self.point(pair[1]))
            post_names = pair
        self.pelvis_missing = [q for q, v in ((p.get("right_asis", "right_asis"), ra),
                                              (p.get("left_asis", "left_asis"), la)) if v is None]
        if posterior is None:
            self.pelvis_missing += (self.lacking(post_names) + self.lacking(pair)) or [
                "posterior pelvis marker"]
        if ra is None or la is None or posterior is None:
            self.pelvis_r = np.full((self.n, 3, 3), np.nan)
            self.pelvis_o = np.full((self.n, 3), np.nan)
            self.pw = self.pd = float("nan")
            return
        self.pelvis_r, self.pelvis_o = pelvis_frame(ra, la, posterior)
        if self.reference is not None and np.isfinite(self.reference.pelvis_width_m):
            self.pw, self.pd = self.reference.pelvis_width_m, self.reference.pelvis_depth_m
        else:
            pw = np.linalg.norm(ra - la, axis=-1)
            pd = np.linalg.norm(self.pelvis_o - posterior, axis=-1)
            self.pw, self.pd = _nanmedian(pw), _nanmedian(pd)
        self.posterior_names = post_names

    def in_pelvis(self, local: np.ndarray) -> np.ndarray:
        return self.pelvis_o + np.einsum("nij,j->ni", self.pelvis_r, local)

    # -- centre methods --------------------------------------------------------------
    def build(self, c: CentreDef) -> tuple[np.ndarray | None, list[str], str]:
        """(trajectory or None, lacking points, description)."""
        p = c.params
        side = 1.0 if c.name.endswith("_r") else -1.0
        m = c.method
        if m in ("harrington2007", "davis1991", "pelvis_offset"):
            if self.pelvis_missing:
                return None, list(self.pelvis_missing), ""
        if m == "harrington2007":
            pw, pd = self.pw * 1000.0, self.pd * 1000.0
            # Harrington et al. 2007, PW and PD in mm, pelvis axes (x fwd, y up, z lat).
            local = np.array([-0.24 * pd - 9.9, -0.30 * pw - 10.9, side * (0.33 * pw + 7.3)])
            return self.in_pelvis(local / 1000.0), [], (
                f"Harrington et al. (2007) regression on pelvis width {self.pw * 100:.1f} cm "
                f"and depth {self.pd * 100:.1f} cm")
        if m == "davis1991":
            path = p.get("leg_length_path")
            leg = p.get("leg_length_m")
            if leg is None and path:
                lack = self.lacking(path)
                if lack:
                    return None, lack, ""
                pts = [self.point(q) for q in path]
                leg = float(np.nanmedian(sum(np.linalg.norm(a - b, axis=-1)
                                             for a, b in zip(pts[:-1], pts[1:], strict=True))))
            if leg is None:
                return None, ["leg_length_m"], ""
            cc = 0.115 * leg - 0.0153
            aa = 0.1288 * leg - 0.04856
            th, be, r = 0.5, 0.314, _MARKER_RADIUS_M
            local = np.array([cc * np.cos(th) * np.sin(be) - (aa + r) * np.cos(be),
                              -cc * np.cos(th) * np.cos(be) - (aa + r) * np.sin(be),
                              side * (self.pw / 2.0 - cc * np.sin(th))])
            return self.in_pelvis(local), [], (
                f"Davis et al. (1991) regression on leg length {leg:.3f} m")
        if m == "pelvis_offset":
            local = np.asarray(p["offset"], float) * self.pw
            return self.in_pelvis(local), [], (
                f"fixed point of the pelvis frame at {list(p['offset'])} x the ASIS width")
        if m == "midpoint":
            names = list(p["landmarks"])
            lack = self.lacking(names)
            if lack:
                return None, lack, ""
            return _mean_of([self.point(q) for q in names]), [], (
                "midpoint of " + ", ".join(names))
        if m == "landmark":
            lack = self.lacking([p["landmark"]])
            if lack:
                return None, lack, ""
            return self.point(p["landmark"]).copy(), [], f"the {p['landmark']} marker"
        if m == "chord":
            names = [p["landmark"], p["plane"], p["proximal"]]
            lack = self.lacking(names)
            if lack:
                return None, lack, ""
            lat, wand, prox = (self.point(q) for q in names)
            off = float(p["offset_m"])
            e1 = _unit(prox - lat)
            w = wand - lat
            e2 = _unit(w - np.sum(w * e1, axis=-1, keepdims=True) * e1)
            length = np.linalg.norm(prox - lat, axis=-1, keepdims=True)
            cphi = np.clip(off / length, -1.0, 1.0)
            # On the sphere of diameter lat-prox (right angle at the centre), on the side of
            # the line away from the lateral wand.
            centre = lat + off * (cphi * e1 - np.sqrt(1.0 - cphi**2) * e2)
            return centre, [], (
                f"chord function: {off * 100:.1f} cm from {p['landmark']} in the plane of "
                f"{p['proximal']}, {p['plane']}, {p['landmark']}")
        if m == "medial_offset":
            names = [p["landmark"], p["proximal"], *p["medial"]]
            lack = self.lacking(names)
            if lack:
                return None, lack, ""
            lat, prox = self.point(p["landmark"]), self.point(p["proximal"])
            med = self.point(p["medial"][1]) - self.point(p["medial"][0])
            u = _unit(lat - prox)
            mperp = _unit(med - np.sum(med * u, axis=-1, keepdims=True) * u)
            off = float(p["offset_m"])
            return lat + off * mperp, [], (
                f"{p['landmark']} moved {off * 100:.1f} cm medially, perpendicular to the limb")
        if m == "rab2002":
            names = [p["landmark"], *p["pair"]]
            toward = p.get("toward", "lumbar")
            lack = self.lacking(names)
            if lack:
                return None, lack, ""
            a, b = self.point(p["pair"][0]), self.point(p["pair"][1])
            mid = 0.5 * (a + b)
            below = self.point(toward)
            if below is None:
                below = self.pelvis_o if not self.pelvis_missing else None
            if below is None:
                return None, [toward], ""
            pair_key = (p["pair"][0], p["pair"][1])
            width = self.widths.get(pair_key)
            if width is None:  # both shoulders measure the same pair
                width = self.widths[pair_key] = _nanmedian(np.linalg.norm(a - b, axis=-1))
            down = _unit(below - mid)
            return self.point(p["landmark"]) + 0.17 * width * down, [], (
                f"Rab et al. (2002): 17 % of the acromion distance ({width * 100:.1f} cm) "
                f"below {p['landmark']}")
        if m == "functional":
            return self.functional(c)
        return None, [f"method {m}"], ""

    def functional(self, c: CentreDef) -> tuple[np.ndarray | None, list[str], str]:
        p = c.params
        clusters = []
        for seg in (p["parent"], p["child"]):
            sd = self.ms.segments.get(seg)
            names = [q for q in (sd.cluster if sd else ()) if q in self.lm]
            if len(names) < 3:
                lack = [q for q in (sd.cluster if sd else (f"{seg} cluster",))
                        if q not in self.lm]
                return None, lack or [f"{seg} cluster"], ""
            obs = np.stack([self.lm[q] for q in names], axis=1)
            ref = cluster_reference(obs)
            if ref is None:
                return None, [f"{seg} cluster seen whole in one frame"], ""
            clusters.append(rigid_fit(ref, obs))
        (rp, tp), (rc, tc) = clusters
        a = np.concatenate([rp, -rc], axis=2)  # (n, 3, 6)
        b = tc - tp
        ok = np.isfinite(a).all(axis=(1, 2)) & np.isfinite(b).all(axis=1)
        if ok.sum() < 10:
            return None, [f"{p['parent']} and {p['child']} clusters seen together"], ""
        aa = a[ok].reshape(-1, 6)
        bb = b[ok].reshape(-1)
        x, *_ = np.linalg.lstsq(aa, bb, rcond=None)
        kind = p.get("kind", "ball")
        how = "SCoRE (Ehrig et al. 2006)"
        if kind == "hinge":
            # The hinge leaves the point free along its axis: move along the null direction
            # to the point closest to another centre (the limb axis then meets the hinge
            # axis at right angles).
            _, _, vt = np.linalg.svd(aa, full_matrices=False)
            v = vt[-1]
            near = self.point(p.get("nearest_to", ""))
            if near is None:
                return None, [p.get("nearest_to", "nearest_to")], ""
            p0 = 0.5 * (tp + np.einsum("nij,j->ni", rp, x[:3]) + tc
                        + np.einsum("nij,j->ni", rc, x[3:]))
            dv = 0.5 * (np.einsum("nij,j->ni", rp, v[:3]) + np.einsum("nij,j->ni", rc, v[3:]))
            use = ok & np.isfinite(near).all(axis=1)
            lam = float(np.sum(dv[use] * (near[use] - p0[use])) / np.sum(dv[use] * dv[use]))
            x = x + lam * v
            how = f"SCoRE hinge axis, point closest to {p['nearest_to']}"
        cp = tp + np.einsum("nij,j->ni", rp, x[:3])
        cc = tc + np.einsum("nij,j->ni", rc, x[3:])
        resid = np.nanmean(np.linalg.norm(cp - cc, axis=-1))
        return 0.5 * (cp + cc), [], (
            f"functional centre between the {p['parent']} and {p['child']} clusters, {how}, "
            f"{ok.sum()} frames, residual {resid * 1000:.1f} mm")

    def run(self) -> None:
        self.calibrate()
        self.pelvis()
        pending = dict(self.ms.centres)
        progress = True
        while pending and progress:
            progress = False
            for name in list(pending):
                alts = pending[name]
                lacks: list[str] = []
                waiting = False
                for c in alts:
                    traj, lack, how = self.build(c)
                    if traj is not None:
                        self.centres[name] = traj
                        self.methods[name] = how
                        break
                    # a lacking point that is a centre still to build: try again later
                    if any(q in pending and q != name for q in lack):
                        waiting = True
                    lacks.extend(q for q in lack if q not in lacks)
                if name in self.centres:
                    del pending[name]
                    progress = True
                elif not waiting:
                    self.missing[name] = tuple(lacks)
                    del pending[name]
                    progress = True
        for name, alts in pending.items():
            self.missing[name] = tuple(q for c in alts for q in c.points())

    def refs(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray],
                            dict[str, np.ndarray]]:
        right: dict[str, np.ndarray] = {}
        long: dict[str, np.ndarray] = {}
        start: dict[str, np.ndarray] = {}
        for seg in self.ms.segments.values():
            if seg.right and not self.lacking(seg.right):
                right[seg.name] = self.point(seg.right[1]) - self.point(seg.right[0])
            if seg.long and not self.lacking(seg.long):
                toe = self.point(f"{seg.name}_FLAT")
                if toe is None:
                    toe = self.point(seg.long[1])
                long[seg.name] = toe - self.point(seg.long[0])
                start[seg.name] = self.point(seg.long[0])
        return right, long, start


def compute_centres(
    markerset: MarkerSet,
    markers: Markers,
    reference: CentreSet | None = None,
    static: bool = False,
) -> CentreSet:
    """Every articular centre ``markerset`` defines, from ``markers`` (canonical axes).

    reference: the static trial's :class:`CentreSet` (computed with this same function
    and no reference): calibrates the carried landmarks the motion lacks and the pelvis
    dimensions.  Centres that cannot be built are listed in :attr:`CentreSet.missing`
    with the landmarks they lacked.  static: ``markers`` is a static standing trial (its
    feet are flat on the floor: see :meth:`_Builder.flatten_feet`).
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        b = _Builder(markerset, markers, reference)
        b.run()
        if static:
            b.flatten_feet()
            b.cluster_calibration()
        right, long, start = b.refs()
        pitch, raw_pitch = _foot_pitch(b, long, start, reference, static)
    return CentreSet(
        rate_hz=markers.rate_hz,
        n_frames=markers.n_frames,
        centres=b.centres,
        methods=b.methods,
        landmarks=b.lm,
        pelvis_rotation=b.pelvis_r,
        pelvis_origin=b.pelvis_o,
        pelvis_width_m=b.pw,
        pelvis_depth_m=b.pd,
        right_refs=right,
        long_refs=long,
        missing=b.missing,
        long_origins=start,
        foot_pitch=pitch,
        raw_foot_pitch=raw_pitch,
        calibrated=b.calibrated,
        clusters=b.clusters,
        bound=b.bound,
        notes=tuple(b.notes),
    )


#: Both ends of a foot's long axis lower than this above their lowest (m): foot flat.
FOOT_FLAT_TOLERANCE_M = 0.015


def _pitch(v: np.ndarray) -> np.ndarray:
    """Angle (rad) by which vectors ``(n, 3)`` point below the horizontal (canonical z up)."""
    with np.errstate(invalid="ignore"):
        return np.arcsin(np.clip(-v[:, 2] / np.linalg.norm(v, axis=1), -1.0, 1.0))


def _foot_pitch(b: _Builder, long: dict[str, np.ndarray], start: dict[str, np.ndarray],
                reference: CentreSet | None, static: bool
                ) -> tuple[dict[str, tuple[float, str]], dict[str, float]]:
    """How far each foot's long reference points below its sole.

    The sole is floor-parallel when the foot is flat: in a static trial (every frame), or in
    the motion's stance frames where both ends of the reference are within
    :data:`FOOT_FLAT_TOLERANCE_M` of their lowest.  A reference calibrated flat in the
    static trial (the ``<foot>_FLAT`` point) needs no correction.
    """
    pitch: dict[str, tuple[float, str]] = {}
    raw: dict[str, float] = {}
    for side in ("r", "l"):
        seg = f"foot_{side}"
        if seg in long:
            vec, origin = long[seg], start[seg]
        elif f"toe_{side}" in b.centres and f"ankle_{side}" in b.centres:
            origin = b.centres[f"ankle_{side}"]
            vec = b.centres[f"toe_{side}"] - origin
        else:
            continue
        if static:
            ang = _pitch(vec)
            sd = b.ms.segments.get(seg)
            if sd is not None and sd.long is not None and not b.lacking(sd.long):
                raw[seg] = float(np.nanmedian(_pitch(b.point(sd.long[1]) - b.point(sd.long[0]))))
            else:
                raw[seg] = float(np.nanmedian(ang))
            pitch[seg] = (0.0 if seg in long else raw[seg], "static trial, feet flat")
            continue
        if f"{seg}_FLAT" in b.calibrated:
            pitch[seg] = (0.0, "calibrated flat in the static trial")
            continue
        if reference is not None and seg in reference.raw_foot_pitch:
            pitch[seg] = (reference.raw_foot_pitch[seg], "from the static trial (feet flat)")
            continue
        end = origin + vec
        z0, z1 = origin[:, 2], end[:, 2]
        ok = np.isfinite(z0) & np.isfinite(z1)
        if ok.sum() < 5:
            continue
        flat = ok & (z0 < np.nanpercentile(z0, 5) + FOOT_FLAT_TOLERANCE_M) & (
            z1 < np.nanpercentile(z1, 5) + FOOT_FLAT_TOLERANCE_M)
        if flat.sum() >= 3:
            beta = float(np.median(_pitch(vec)[flat]))
            pitch[seg] = (beta, f"foot flat in {int(flat.sum())} stance frames")
    for seg, (beta, how) in pitch.items():
        if abs(beta) > 1e-9:
            b.notes.append(f"{seg}: its long axis points {np.degrees(beta):.1f} deg below the "
                           f"sole ({how}); the ankle's rest value corrects it")
    return pitch, raw
