"""The faster paths of reading, kinematics and forward kinematics against what they
replace: the compiled DH chain against its Python source and the numpy chain, the
scalar Khalil-Kleinfinger constants against the array ones, the lab-frame percentile
against numpy's, the batched segment means and derivatives against one call each."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from gaitlab.analysis import analyze as A
from gaitlab.capture import lab_frame as LF
from gaitlab.kinematics import derivatives
from gaitlab.kinematics import joint_angles as J
from gaitlab.model import markersets
from gaitlab.model._fk_kernel import segment_poses
from gaitlab.model.skeleton import kk_constant, kk_from_rotation, kk_transform, rot_x, rot_z


def _random_rotations(rng, k):
    a = rng.normal(size=(k, 3, 3))
    q, r = np.linalg.qr(a)
    return q * np.sign(np.linalg.det(q))[:, None, None]


def _chain(rng, nf=12, nd=8, n=40):
    ante = np.array([-1] + [int(rng.integers(-1, i)) for i in range(1, nf)], dtype=np.int64)
    sigma = rng.integers(0, 3, nf).astype(np.int64)
    coord = np.array([int(rng.integers(0, nd)) if s < 2 else -1 for s in sigma],
                     dtype=np.int64)
    r0 = _random_rotations(rng, nf)
    p0 = rng.normal(size=(nf, 3))
    seg_frame = np.array(sorted(rng.choice(nf, 5, replace=False)), dtype=np.int64)
    seg_off = _random_rotations(rng, 5)
    q = rng.normal(size=(n, nd))
    q[3, 2] = np.nan
    return q, ante, sigma, coord, r0, p0, seg_frame, seg_off


def test_fk_kernel_equals_its_python_source():
    rng = np.random.default_rng(3)
    for _ in range(5):
        args = _chain(rng)
        n, s = args[0].shape[0], args[6].shape[0]
        out_c = (np.empty((s, n, 3, 3)), np.empty((s, n, 3)))
        out_p = (np.empty((s, n, 3, 3)), np.empty((s, n, 3)))
        segment_poses(*args, *out_c)
        segment_poses.py_func(*args, *out_p)
        for a, b in zip(out_c, out_p, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def walk(shared_data):
    d = shared_data / "opensim-gait2354"
    if not (d / "subject01_walk1.trc").is_file():
        pytest.skip("subject01 files not in the shared data")
    from gaitlab.jobs import run_job

    settings = A.AnalysisSettings(static=d / "subject01_static.trc", dynamics=False,
                                  plots=False)
    return run_job(A.analyze(d / "subject01_walk1.trc", settings))


def test_forward_kinematics_compiled_matches_numpy(walk):
    for res in (walk.angles, walk.other_angles):
        sk, q = res.skeleton, res.q
        (ra, oa), (rb, ob) = sk.forward_kinematics(q), sk.forward_kinematics_numpy(q)
        assert ra.keys() == rb.keys()
        for k in ra:
            np.testing.assert_allclose(ra[k], rb[k], rtol=0, atol=1e-14)
            np.testing.assert_allclose(oa[k], ob[k], rtol=0, atol=1e-14)
        # the pose kept by the reconstruction is the skeleton's forward kinematics
        for k in ra:
            np.testing.assert_array_equal(res.pose[0][k], ra[k])


def test_kk_constants_scalar_match_arrays():
    rng = np.random.default_rng(5)
    for _ in range(300):
        g, a, th = rng.uniform(-np.pi, np.pi, 3)
        b, d, r = rng.normal(size=3)
        rot, p = kk_constant(g, b, a, d, th, r)
        t = kk_transform(g, b, a, d, th, r)
        np.testing.assert_allclose(rot, t[:3, :3], atol=1e-15)
        np.testing.assert_allclose(p, t[:3, 3], atol=1e-14)
        # and back: the parameters reproduce the transform (generic and parallel z)
        params = kk_from_rotation(rot, p)
        np.testing.assert_allclose(kk_transform(*params), t, atol=1e-12)
    for alpha in (0.0, np.pi):
        rot = rot_z(0.4) @ rot_x(alpha) @ rot_z(-1.1)
        p = np.array([0.1, -0.2, 0.3])
        params = kk_from_rotation(rot, p)
        t = kk_transform(*params)
        np.testing.assert_allclose(t[:3, :3], rot, atol=1e-12)
        np.testing.assert_allclose(t[:3, 3], p, atol=1e-12)


def test_lab_frame_percentile_matches_numpy():
    rng = np.random.default_rng(7)
    for _ in range(3000):
        n, k = int(rng.integers(1, 60)), int(rng.integers(1, 10))
        a = rng.normal(size=(n, k)) * 10 ** rng.uniform(-3, 3)
        a[rng.random((n, k)) < rng.uniform(0, 0.9)] = np.nan
        if rng.random() < 0.1:
            a[:, 0] = np.nan
        q = float(rng.choice([2, 5, 10, 95, 98, rng.uniform(0, 100)]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = np.nanpercentile(a, q, axis=0)
        np.testing.assert_array_equal(LF._nanpercentile(a, q), ref)


def test_label_groups_cached_equal_fresh():
    labels = ("RASI", "LASI", "RPSI", "LPSI", "R.Heel", "LTOE", "C7", "STRN", "V.Sacral")
    fresh = {g: list(v) for g, v in LF._label_groups.__wrapped__(labels).items()}
    assert LF.label_groups(labels) == fresh
    got = LF.label_groups(list(labels))
    got["foot"].append(99)  # a caller's copy: the cache is not changed
    assert LF.label_groups(labels) == fresh


def test_markerset_choice_cached_equal_fresh(walk):
    d = Path(walk.source).parent
    from gaitlab.io import read_capture

    lab = read_capture(d / "subject01_walk1.trc").markers.labels
    a = markersets.choose_markerset(lab)
    markersets._choose_cached.cache_clear()
    b = markersets.choose_markerset(lab)
    assert a.markerset == b.markerset and a.score == b.score and a.how == b.how


def test_geometry_batched_means_equal_single(walk):
    cs, frames = walk.centres, walk.angles.frames
    offsets, points, lengths = J.geometry(frames, cs)
    with np.errstate(invalid="ignore"):
        for spec in J.TOPOLOGY:
            if spec.centre in cs.centres:
                one = J._local_mean(frames.rotation[spec.parent], frames.origin[spec.parent],
                                    cs.centres[spec.centre])
                np.testing.assert_array_equal(offsets[spec.name], one)
            if spec.distal and spec.distal in cs.centres and spec.centre in cs.centres:
                one = float(np.nanmean(np.linalg.norm(
                    cs.centres[spec.distal] - cs.centres[spec.centre], axis=1)))
                assert lengths[spec.child] == one
    rng = np.random.default_rng(2)
    rot = _random_rotations(rng, 50)
    org = rng.normal(size=(50, 3))
    pts = [rng.normal(size=(50, 3)) for _ in range(4)]
    pts[1][[3, 7]] = np.nan
    pts[2][:] = np.nan
    for batched, p in zip(J._local_means(rot, org, pts), pts, strict=True):
        np.testing.assert_array_equal(batched, J._local_mean(rot, org, p))


def test_stacked_derivatives_equal_per_segment(walk):
    rots, rate = walk.segment_rotation, walk.rate_hz
    stacked = derivatives.angular_velocity_stacked(np.stack(list(rots.values()), axis=1),
                                                   rate)
    for i, r in enumerate(rots.values()):
        np.testing.assert_allclose(stacked[:, i], derivatives.angular_velocity(r, rate),
                                   rtol=0, atol=1e-13)
    # the analysis' segment derivatives: each segment as its own calls gave it
    from gaitlab.kinematics.filtering import lowpass

    for sm in walk.body.segments:
        com = walk.segment_com[sm.name]
        v, a = derivatives.velocity_acceleration(com, rate)
        np.testing.assert_array_equal(walk.segment_com_velocity[sm.name], v)
        a = lowpass(a, rate, walk.settings.cutoff_hz)[0]
        np.testing.assert_allclose(walk.segment_com_acceleration[sm.name], a, rtol=1e-12,
                                   atol=1e-12)
    coords = walk.coordinates
    for k, x in coords.items():
        np.testing.assert_array_equal(walk.velocities[k], derivatives.derivative(x, rate))


def test_error_statistics_stacked_equal_per_limb(walk):
    for ja in (walk.angles, walk.other_angles):
        with np.errstate(invalid="ignore"):
            mean = {k: float(np.nanmean(v) * 100.0) for k, v in ja.error_m.items()
                    if np.isfinite(v).any()}
            peak = {k: float(np.nanmax(v) * 100.0) for k, v in ja.error_m.items()
                    if np.isfinite(v).any()}
        assert ja.error_cm() == mean and list(ja.error_cm()) == list(mean)
        assert ja.error_max_cm() == peak


def test_constant_steps_equal_their_parameters():
    from gaitlab.model import skeleton as S

    zero = np.zeros(3)
    steps = [(S._P_X, zero), (S._P_X.T @ S._P_Y, zero), (S._P_Y.T, zero),
             (S.OPENSIM_GROUND, zero)]
    assert S._CONSTANT_STEPS == tuple(kk_from_rotation(*s) for s in steps)


def test_constant_parts_kernel_equals_its_python_source_and_the_scalar_constants(walk):
    from gaitlab.model._fk_kernel import constant_parts
    from gaitlab.model.skeleton import _kk_constant_floats

    rng = np.random.default_rng(5)
    frames = [f for res in (walk.angles, walk.other_angles) for f in res.skeleton.frames]
    params = np.array([(f.gamma, f.b, f.alpha, f.d, f.theta, f.r) for f in frames])
    # and random ones, with signed zeros and right angles
    extra = rng.normal(size=(40, 6))
    extra[::3, 0] = -0.0
    extra[1::3, 2] = np.pi / 2
    extra[2::3, 3:] = 0.0
    params = np.concatenate([params, extra])
    k = params.shape[0]
    out_c = (np.empty((k, 3, 3)), np.empty((k, 3)))
    out_p = (np.empty((k, 3, 3)), np.empty((k, 3)))
    constant_parts(params, *out_c)
    constant_parts.py_func(params, *out_p)
    for a, b in zip(out_c, out_p, strict=True):
        assert a.tobytes() == b.tobytes()  # the same bits, signed zeros included
    scalar = [_kk_constant_floats(*row) for row in params.tolist()]
    assert out_c[0].tobytes() == np.array([r for r, _ in scalar]).tobytes()
    assert out_c[1].tobytes() == np.array([p for _, p in scalar]).tobytes()
    # a skeleton's blocks are these
    sk = walk.angles.skeleton
    rot, off = sk._constant_blocks
    assert rot.shape == (len(sk.frames), 3, 3) and off.shape == (len(sk.frames), 3)
    assert rot.tobytes() == np.array([_kk_constant_floats(f.gamma, f.b, f.alpha, f.d,
                                                          f.theta, f.r)[0]
                                      for f in sk.frames]).tobytes()


def test_geometry_with_a_static_geometry_is_the_motion_geometry_with_its_legs(walk,
                                                                              shared_data):
    from gaitlab.analysis.calibration import calibrate
    from gaitlab.io import read_capture

    d = shared_data / "opensim-gait2354"
    cal = calibrate(d / "subject01_static.trc",
                    trial_labels=read_capture(d / "subject01_walk1.trc").markers.labels)
    for ja in (walk.angles, walk.other_angles):
        known = cal.geometry(ja.skeleton.structure)
        off, pts, lens = J.geometry(ja.frames, walk.centres)
        # what reconstruct did with the motion's means: the static pelvis and legs over them
        for spec in J.TOPOLOGY:
            if spec.parent in J._LEG_GEOMETRY and spec.name in known.offsets:
                off[spec.name] = known.offsets[spec.name]
        for seg in J._LEG_GEOMETRY:
            pts[seg] = {**pts.get(seg, {}), **known.points.get(seg, {})}
        lens.update({k: v for k, v in known.lengths.items() if k in J._LEG_GEOMETRY})
        off2, pts2, lens2 = J.geometry(ja.frames, walk.centres, known)
        assert list(off2) == [k for k in off if k in off2]
        assert list(lens2) == [k for k in lens if k in lens2]
        for k, v in off2.items():
            assert v.tobytes() == off[k].tobytes(), k
        for k, v in lens2.items():
            assert v == lens[k] or (np.isnan(v) and np.isnan(lens[k])), k
        for seg, own in pts2.items():
            merged = {**own, **known.points.get(seg, {})} if seg in J._LEG_GEOMETRY else own
            assert list(merged) == list(pts[seg]), seg
            for k, v in merged.items():
                assert v.tobytes() == pts[seg][k].tobytes(), (seg, k)


def test_angular_velocity_kernel_equals_its_python_source_and_numpy(walk):
    rots, rate = walk.segment_rotation, walk.rate_hz
    r = np.stack(list(rots.values()), axis=1)  # (n, k, 3, 3), as segment_derivatives
    r_gap = r.copy()
    r_gap[5, 2] = np.nan  # a gap: NaN next to it, as numpy's
    for x in (r, r_gap, r[:2], r[:, ::2]):
        n, k = x.shape[:2]
        out_c, out_p = np.empty((n, k, 3)), np.empty((n, k, 3))
        derivatives._angular_velocity_kernel(x, 1.0 / rate, out_c)
        derivatives._angular_velocity_kernel.py_func(x, 1.0 / rate, out_p)
        ref = derivatives._angular_velocity_stacked_numpy(x, rate)
        assert out_c.tobytes() == out_p.tobytes()
        assert out_c.tobytes() == ref.tobytes()  # the same bits as numpy's operations
        assert derivatives.angular_velocity_stacked(x, rate).tobytes() == ref.tobytes()



def test_all_finite_is_numpys():
    for v in (np.zeros(3), np.array([1.0, np.nan, 2.0]), np.array([np.inf, 0.0, 0.0]),
              np.full(3, -0.0), np.zeros((2, 3)), np.array([1, 2, 3]), np.zeros(0),
              np.full(20, 1.0)):
        assert J._all_finite(v) == bool(np.isfinite(v).all()), v
