"""Reference, feedforward and the MuJoCo simulation job (short runs on subject01_walk1)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from gaitlab.analysis.analyze import AnalysisSettings, analyze
from gaitlab.errors import JobCancelled, ParameterError, PhysicsError
from gaitlab.io import read_capture
from gaitlab.jobs import Progress, run_job
from gaitlab.synthesis.controller import (
    ControllerSettings,
    TrackingController,
    feedforward,
    sample_reference,
)
from gaitlab.synthesis.mujoco_model import ContactSettings, build_mujoco_model
from gaitlab.synthesis.normalisation import Morphology
from gaitlab.synthesis.reference import prepare_reference
from gaitlab.synthesis.resynthesis import (
    default_controller,
    gait_cycle_s,
    leg_length,
    pd_controller,
    source_ground_reaction,
)
from gaitlab.synthesis.simulation import simulate
from gaitlab.synthesis.whole_body import WholeBodyController, contact_feedforward


@pytest.fixture(scope="module")
def setup(shared_data: Path):
    folder = shared_data / "opensim-gait2354"
    cap = read_capture(folder / "subject01_walk1.trc", grf=folder / "subject01_walk1_grf.mot",
                       external_loads=folder / "subject01_walk1_grf.xml")
    res = run_job(analyze(cap, AnalysisSettings(mass_kg=72.6, plots=False,
                                                static=folder / "subject01_static.trc")))
    grf, source, floor = source_ground_reaction(res)
    ref = prepare_reference(res.angles.skeleton, res.body, res.angles.q, res.time, grf, floor)
    ch = build_mujoco_model(res.angles.skeleton, res.body, ref.soles, floor,
                            contact=ContactSettings(timeconst_s=0.04))
    morph = Morphology(72.6, leg_length(res.angles.skeleton, ref.q, floor))
    return res, grf, source, floor, ref, ch, morph


def test_the_treadmill_is_made_over_ground_with_the_measured_belt(setup):
    res, grf, source, floor, ref, *_ = setup
    assert source == "plates" and floor == pytest.approx(-0.0075)
    # the belt, measured from the flattest stance frames (file: 1.12 m/s from the feet)
    assert ref.ground_velocity[0] == pytest.approx(-1.13, abs=0.02)
    col = res.angles.skeleton.coordinates.index("root.tx")
    progress = ref.q_source[-1, col] - ref.q_source[0, col]
    assert progress == pytest.approx(1.13 * (res.time[-1] - res.time[0]), rel=0.05)
    assert gait_cycle_s(ref) == pytest.approx(1.22, abs=0.03)
    # the re-planting moves the source little
    assert ref.report["joint_correction_deg_rms"] < 2.0
    assert ref.report["pelvis_correction_cm_max"] < 3.0


def test_steps_off_the_plates_take_the_estimate(setup):
    """A step the plates did not see (here: one of walk1's right stance phases with its
    plate force removed) takes gaitlab's estimate; the measured steps stay as they are."""
    from gaitlab.synthesis.resynthesis import _fill_off_plate_steps

    res, grf, source, *_ = setup
    dyn = res.dynamics
    assert source == "plates"
    assert all(g.source == "plates" for g in grf.values())  # walk1: every step on a plate
    on = np.asarray(dyn.support.contact["right"], bool)
    edges = np.diff(np.concatenate([[0], on.astype(int), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    assert starts.size >= 2
    a, b = int(starts[1]), int(stops[1])
    f = np.nan_to_num(np.asarray(dyn.lab.grf["right"].force, float))
    cop = np.asarray(dyn.lab.grf["right"].cop, float).copy()
    fm = np.nan_to_num(np.asarray(dyn.lab.grf["right"].free_moment, float))
    measured = f.copy()
    f[a:b] = 0.0  # that step off the plates
    assert _fill_off_plate_steps(dyn, "right", f, cop, fm)
    est = np.nan_to_num(np.asarray(dyn.estimate.feet["right"].force, float))
    np.testing.assert_array_equal(f[a:b], est[a:b])
    assert f[a:b, 2].max() > 0.8 * 72.6 * 9.81  # the estimate carries the body
    keep = np.ones(f.shape[0], bool)
    keep[a:b] = False
    np.testing.assert_array_equal(f[keep], measured[keep])
    # the measured steps alone: nothing to fill
    assert not _fill_off_plate_steps(dyn, "right", measured.copy(), cop.copy(), fm.copy())


def test_feedforward_is_mujoco_inverse_dynamics_and_the_residual_is_the_datas(setup):
    res, grf, source, floor, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.0, 0.3)
    ff = feedforward(ch, smp, morph)
    # the source's inconsistency between kinematics and plates: OpenSim-like residuals
    rf = np.sqrt(np.mean(np.sum(ff.residual[:, :3] ** 2, axis=1)))
    assert 5.0 < rf < 250.0
    # with no ground reaction the feedforward is exactly qfrc_inverse, and forward dynamics
    # driven by it (torques + residual on the root) gives the reference acceleration back
    none = replace(smp, grf_force={s: np.zeros_like(v) for s, v in smp.grf_force.items()})
    ff0 = feedforward(ch, none, morph)
    m = ch.model
    d = mujoco.MjData(m)
    m.actuator_biasprm[:, 1:3] = 0.0
    saved = int(m.opt.disableflags)
    m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    try:
        for k in (0, 120, 250):
            d.qpos[:], d.qvel[:] = smp.qpos[k], smp.qvel[k]
            d.ctrl[:] = ff0.torque[k]
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[ch.root_dof] = ff0.residual[k]
            mujoco.mj_forward(m, d)
            np.testing.assert_allclose(d.qacc, smp.qacc[k], atol=1e-6)
    finally:
        m.opt.disableflags = saved
    # normalised per kg and times another mass: linear in the mass
    other = ff.for_character("mass", Morphology(55.0, morph.leg_length_m))
    np.testing.assert_allclose(other.torque, ff.torque * 55.0 / 72.6, rtol=1e-12)


def test_open_loop_torques_fall_quickly(setup):
    *_, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.0, 1.0)
    ff = feedforward(ch, smp, morph)
    open_loop = ControllerSettings(joint_stiffness=1e-9, damping_time_s=0.0,
                                   arm_frequency_hz=0.0)
    ctl = TrackingController(ch, smp, ff, open_loop, 72.6, morph.leg_length_m)
    with pytest.raises(PhysicsError) as err:
        run_job(simulate(ch, ctl, smp))
    assert err.value.time_s is not None and err.value.time_s < 0.6


def test_the_simulation_is_a_cancellable_job_with_progress(setup):
    *_, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.0, 0.3)
    ff = feedforward(ch, smp, morph)
    ctl = TrackingController(ch, smp, ff, pd_controller(), 72.6, morph.leg_length_m)
    steps: list[Progress] = []
    sim = run_job(simulate(ch, ctl, smp), on_progress=steps.append)
    assert steps[0].fraction == 0.0 and steps[-1].fraction == 1.0 and len(steps) >= 6
    assert sim.n_steps == smp.n - 1
    assert np.isfinite(sim.qpos).all()
    # it stays up and on its reference over these 0.3 s, the feet carry the weight
    drop = smp.qpos[1:, 2] - sim.qpos[:, 2]
    assert np.abs(drop).max() < 0.03
    fz = sim.contact_force["right"][:, 2] + sim.contact_force["left"][:, 2]
    assert 0.6 < fz[50:].mean() / (72.6 * 9.81) < 1.6
    ctl2 = TrackingController(ch, smp, ff, pd_controller(), 72.6, morph.leg_length_m)
    calls = []

    def cancel() -> bool:
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(JobCancelled):
        run_job(simulate(ch, ctl2, smp), is_cancelled=cancel)


def test_contact_feedforward_lets_the_floor_balance_the_root(setup):
    res, grf, source, floor, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.0, 0.6)
    plain = feedforward(ch, smp, morph)
    ff, forces = contact_feedforward(ch, smp, morph)
    # the floor pushes (never pulls), within the friction cone, only under feet the
    # source stood on, and carries about the body weight
    assert (forces[:, :, 2] >= 0).all()
    horiz = np.hypot(forces[:, :, 0], forces[:, :, 1])
    assert (horiz <= 0.8 * forces[:, :, 2] + 1e-6).all()
    for k, s in enumerate(("right", "left")):
        assert (forces[smp.grf_force[s][:, 2] <= 20.0, k] == 0).all()
    total = forces[:, :, 2].sum(axis=1)
    measured = smp.grf_force["right"][:, 2] + smp.grf_force["left"][:, 2]
    assert np.corrcoef(total, measured)[0, 1] > 0.9
    # far less is left for a root assist than with the measured forces at their cop
    rms = lambda r: float(np.sqrt(np.mean(np.sum(r[:, :3] ** 2, axis=1))))  # noqa: E731
    assert rms(ff.residual) < 0.5 * rms(plain.residual)
    # the torques are the inverse dynamics with those forces: what they and the residual
    # leave of MuJoCo's inverse dynamics (contacts off) is Jc^T f, whose root rows are the
    # floor's net force
    m = ch.model
    d = mujoco.MjData(m)
    saved = int(m.opt.disableflags)
    m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    try:
        for k in (30, 150, 280):
            d.qpos[:], d.qvel[:], d.qacc[:] = smp.qpos[k], smp.qvel[k], smp.qacc[k]
            mujoco.mj_inverse(m, d)
            qc = d.qfrc_inverse.copy()
            qc[ch.dof_index] -= ff.torque[k]
            qc[ch.root_dof] -= ff.residual[k]
            np.testing.assert_allclose(qc[:3], forces[k].sum(axis=0), atol=1e-6)
            assert np.abs(qc).max() > 100.0
    finally:
        m.opt.disableflags = saved


def test_whole_body_control_keeps_the_walk_on_track_with_the_floor(setup):
    *_, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.0, 0.5)
    ff, _ = contact_feedforward(ch, smp, morph)
    st = default_controller()
    ctl = WholeBodyController(ch, smp, ff, st, 72.6, morph.leg_length_m)
    sim = run_job(simulate(ch, ctl, smp))
    assert np.isfinite(sim.qpos).all() and sim.n_steps == smp.n - 1
    # tracking: joints within a few degrees, pelvis within a centimetre or two
    err = np.degrees(sim.qpos[:, ch.qpos_index] - smp.qpos[1:, ch.qpos_index])
    assert np.sqrt(np.mean(err ** 2)) < 2.0
    assert np.abs(sim.qpos[:, :3] - smp.qpos[1:, :3]).max() < 0.03
    # the contact forces MuJoCo produced are the ones the controller planned
    planned = ctl.planned[:-1, :, 2].sum(axis=1)
    real = sim.contact_force["right"][:, 2] + sim.contact_force["left"][:, 2]
    assert np.abs(planned - real).mean() < 0.05 * 72.6 * 9.81
    # the weak root assist stays small next to the body weight
    assert np.sqrt(np.mean(np.sum(sim.assist[:, :3] ** 2, axis=1))) < 0.06 * 72.6 * 9.81


def test_the_compiled_contact_solve_is_the_numpy_one(setup):
    *_, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.55, 0.25)  # heel strike and double support
    ff, _ = contact_feedforward(ch, smp, morph)
    runs = []
    for compiled in (True, False):
        st = replace(default_controller(), compiled=compiled)
        ctl = WholeBodyController(ch, smp, ff, st, 72.6, morph.leg_length_m)
        assert ctl._compiled == compiled
        # compiled: the simulation's per-step path is the one-call kernel
        assert (ctl.bind(mujoco.MjData(ch.model)) is not None) == compiled
        sim = run_job(simulate(ch, ctl, smp))
        runs.append((sim.torque, ctl.planned))
    np.testing.assert_allclose(runs[0][0], runs[1][0], atol=1e-6)
    np.testing.assert_allclose(runs[0][1], runs[1][1], atol=1e-6)
    total = runs[0][1][:-1, :, 2].sum(axis=1)  # the feet carried the body
    assert 0.8 < total.mean() / (72.6 * 9.81) < 1.2


def test_the_momentum_plan_is_opt_in_and_carries_the_centre_of_mass(setup):
    """mpc_horizon_s > 0: the sole spheres' forces planned over a horizon for the
    reference's centre of mass and angular momentum (gaitlab.synthesis.momentum_mpc),
    the whole-body solve pulled towards them; release_unloaded: a touching sphere given
    no force may leave the floor.  The compiled solve; the plan is off by default."""
    from gaitlab.synthesis.momentum_mpc import centroidal_inertia

    *_, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.0, 0.4)
    ff, _ = contact_feedforward(ch, smp, morph)
    assert WholeBodyController(ch, smp, ff, default_controller(), 72.6,
                               morph.leg_length_m)._mpc is None
    st = replace(default_controller(), mpc_horizon_s=0.3, mpc_dt_s=0.02, mpc_interval=5,
                 mpc_com_frequency_hz=2.0, mpc_weight=0.5, release_unloaded=True)
    ctl = WholeBodyController(ch, smp, ff, st, 72.6, morph.leg_length_m)
    mpc = ctl._mpc
    assert ctl._compiled and ctl.bind(mujoco.MjData(ch.model)) is None
    assert mpc.kstep == round(0.02 / ctl.h) and mpc.nk == 15
    # the reference's centroidal quantities: velocity the derivative of the position
    np.testing.assert_allclose(np.gradient(mpc.com, ctl.h, axis=0)[5:-5],
                               mpc.vcom[5:-5], atol=0.02)
    # on the reference's own state the plan carries what its centre of mass needs,
    # pushing only and within friction, with the spheres touching now
    d = mujoco.MjData(ch.model)
    k = 60
    d.qpos[:], d.qvel[:] = smp.qpos[k], smp.qvel[k]
    mujoco.mj_forward(ch.model, d)
    mujoco.mj_subtreeVel(ch.model, d)
    rb = ctl._root_body
    ic = centroidal_inertia(ch.model, d, d.subtree_com[rb])
    np.testing.assert_allclose(ic, ic.T, atol=1e-9)
    assert np.linalg.eigvalsh(ic).min() > 0.5  # kg m^2
    pts = ctl.solver.bottoms(d)
    touching = pts[:, 2] - ctl.solver.floor < 0.0
    assert touching.sum() >= 2
    f, on = mpc.solve(k, d.subtree_com[rb].copy(), d.subtree_linvel[rb].copy(),
                      d.subtree_angmom[rb].copy(), pts, touching)
    assert (on == touching).all() and not f[~on].any()
    acc = np.gradient(mpc.vcom[:, 2], ctl.h)
    want = mpc.mass * (acc[k:k + 10].mean() + 9.81)
    # (the reference force, 6 % off here, would not do)
    assert f[:, 2].sum() == pytest.approx(want, rel=0.04)
    assert (f[:, 2] >= 0).all()
    assert (np.hypot(f[:, 0], f[:, 1]) <= 0.8 * f[:, 2] + 1e-9).all()
    # simulated: the walk tracked, the plan re-made every mpc_interval steps, the floor
    # carrying the body
    sim = run_job(simulate(ch, ctl, smp))
    assert mpc.solves == pytest.approx(smp.n / 5, abs=2)
    err = np.degrees(sim.qpos[:, ch.qpos_index] - smp.qpos[1:, ch.qpos_index])
    assert np.sqrt(np.mean(err ** 2)) < 2.5
    assert np.abs(sim.qpos[:, :3] - smp.qpos[1:, :3]).max() < 0.02
    total = sim.contact_force["right"][:, 2] + sim.contact_force["left"][:, 2]
    assert 0.8 < total.mean() / (72.6 * 9.81) < 1.2
    # release_reference_m: the reference's sphere heights, the same as the plan's
    ctl2 = WholeBodyController(ch, smp, ff, replace(st, release_reference_m=0.005), 72.6,
                               morph.leg_length_m)
    np.testing.assert_allclose(ctl2._ref_z, mpc.pts[:, :, 2], atol=1e-9)
    assert (ctl2._ref_z.min(axis=1) - ctl.solver.floor < 0.0).all()  # a foot stands
    for name, value in (("mpc_weight", -1.0), ("mpc_dt_s", 0.0), ("mpc_interval", 0),
                        ("release_reference_m", -0.1)):
        with pytest.raises(ParameterError, match=name):
            replace(default_controller(), **{name: value}).validate()


def _plan_setting(**kw):
    """docs/findings/resynthesis.md round 4's momentum plan setting."""
    return replace(default_controller(), mpc_horizon_s=0.3, mpc_dt_s=0.02, mpc_interval=5,
                   mpc_com_frequency_hz=2.0, mpc_angular_weight=1.0, mpc_weight=0.5,
                   mpc_ridge=0.1, mpc_orientation_hz=1.0, release_unloaded=True,
                   release_reference_m=0.005, **kw)


def test_the_compiled_solve_with_the_plan_and_the_release_is_the_numpy_one(setup):
    """compiled=True with the momentum plan: the kernel (_wbc_kernel.plan_prior) takes
    the plan's first knot as a per-sphere prior and releases unloaded spheres as the
    numpy solve does; on the simulated states of a walk through heel strike the two
    solves (each re-planning on the state) agree, and the kernel is its Python source
    compiled."""
    from gaitlab.synthesis._wbc_kernel import plan_prior

    *_, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.45, 0.35)
    ff, _ = contact_feedforward(ch, smp, morph)
    ctls = {c: WholeBodyController(ch, smp, ff, _plan_setting(compiled=c), 72.6,
                                   morph.leg_length_m) for c in (True, False)}
    assert ctls[True]._compiled and not ctls[False]._compiled
    assert ctls[True].bind(mujoco.MjData(ch.model)) is None  # the per-step update path
    assert ctls[True]._mpc.solves == 0  # loading the kernel made no plan
    sim = run_job(simulate(ch, ctls[True], smp))
    d = mujoco.MjData(ch.model)
    released = 0
    worst = 0.0
    for k in range(0, sim.qpos.shape[0] - 1, 3):
        d.qpos[:], d.qvel[:] = sim.qpos[k], sim.qvel[k]
        mujoco.mj_forward(ch.model, d)
        out = []
        for c in (True, False):
            ctl = ctls[c]
            ctl._mpc.last_step = -10 ** 9  # re-plan on this state
            ctl.update(k + 1, d)
            out.append((ctl._c0.copy(), ctl.planned[k + 1].copy()))
        scale = 72.6 * 9.81
        worst = max(worst, np.abs(out[0][1] - out[1][1]).max() / scale,
                    np.abs(out[0][0] - out[1][0]).max() / (scale * 0.1))
        args = tuple(a.copy() if isinstance(a, np.ndarray) else a
                     for a in ctls[True].last_kernel_args)
        got = plan_prior(*args)
        for a, b in zip(got, plan_prior.py_func(*args), strict=True):
            np.testing.assert_array_equal(a, b)
        # the release acted on this state if holding every sphere solves differently
        held = args[:-1] + (np.zeros(3),)
        released += not np.array_equal(plan_prior(*held)[1], got[1])
    assert worst < 1e-6
    assert released >= 3
    total = sim.contact_force["right"][:, 2] + sim.contact_force["left"][:, 2]
    assert 0.8 < total.mean() / (72.6 * 9.81) < 1.2


def test_the_compiled_plan_is_the_numpy_one(setup):
    """The momentum plan's least squares built by _mpc_kernel.build_plan (compiled=True)
    equals the numpy build (to 1e-12: sums in another order) and its py_func, on the
    reference's states moved off it; the plans made from them are the same."""
    from gaitlab.synthesis._mpc_kernel import build_plan

    *_, ref, ch, morph = setup
    smp = sample_reference(ch, ref, 0.0, 1.3)
    ctl = WholeBodyController(ch, smp, None, _plan_setting(), 72.6, morph.leg_length_m)
    mpc = ctl._mpc
    assert mpc.compiled
    d = mujoco.MjData(ch.model)
    rng = np.random.default_rng(3)
    sizes = set()
    for k in range(0, smp.n, 23):
        d.qpos[:], d.qvel[:] = smp.qpos[k], smp.qvel[k]
        d.qpos[:3] += rng.normal(scale=0.005, size=3)
        mujoco.mj_forward(ch.model, d)
        mujoco.mj_subtreeVel(ch.model, d)
        rb = ctl._root_body
        com, vcom, am = (x[rb].copy() for x in (d.subtree_com, d.subtree_linvel,
                                                 d.subtree_angmom))
        pts = ctl.solver.bottoms(d)
        touching = pts[:, 2] - ctl.solver.floor < ctl.solver.margin
        dam = rng.normal(scale=0.5, size=3)
        steps = np.minimum(k + mpc.kstep * np.arange(mpc.nk + 1), mpc.n - 1)
        args = (k, com, vcom, am, dam, pts, touching, steps, mpc.pts, mpc.standing,
                mpc.foot_of, mpc.floor, mpc.contact_m, mpc.com, mpc.vcom, mpc.am, mpc.ref_f,
                mpc.gen, mpc.ridge, mpc.dt, mpc.mass, mpc.g, mpc.wp, mpc.wv, mpc.wl)
        got = build_plan(*args)
        for a, b in zip(got, build_plan.py_func(*args), strict=True):
            np.testing.assert_array_equal(a, b)
        want = mpc._build(k, steps, com, vcom, am, dam, pts, touching)
        assert got[0].shape == want[0].shape
        np.testing.assert_array_equal(got[2], want[2])
        for a, b in ((got[0], want[0]), (got[1], want[1]), (got[3], want[3])):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
        sizes.add(got[0].shape[1])
        plans = []
        for compiled in (True, False):
            mpc.compiled = compiled
            f, on = mpc.solve(k, com, vcom, am, pts, touching, dam)
            plans.append((f.copy(), on.copy(), mpc.plan_wrench.copy()))
        mpc.compiled = True
        assert np.array_equal(plans[0][1], plans[1][1])
        np.testing.assert_allclose(plans[0][0], plans[1][0], atol=1e-7)
        np.testing.assert_allclose(plans[0][2], plans[1][2], atol=1e-7)
    assert len(sizes) > 3 and max(sizes) > 200  # the schedule changes along the walk


def test_the_kernels_rotation_error_is_mujocos():
    from gaitlab.synthesis._wbc_kernel import rotation_error

    rng = np.random.default_rng(7)
    for _ in range(50):  # include rotations past 180 deg and near the identity
        qa, qb = rng.normal(size=4), rng.normal(size=4)
        qa, qb = qa / np.linalg.norm(qa), qb / np.linalg.norm(qb)
        ra, rb = np.zeros(9), np.zeros(9)
        mujoco.mju_quat2Mat(ra, qa)
        mujoco.mju_quat2Mat(rb, qb)
        ra, rb = ra.reshape(3, 3), rb.reshape(3, 3)
        q, want, got = np.zeros(4), np.zeros(3), np.zeros(3)
        mujoco.mju_mat2Quat(q, (ra @ rb.T).ravel())
        mujoco.mju_quat2Vel(want, q, 1.0)
        rotation_error(ra, rb, got)
        np.testing.assert_allclose(got, want, atol=1e-9)
    got = np.ones(3)
    rotation_error(np.eye(3), np.eye(3), got)
    assert np.array_equal(got, np.zeros(3))


def test_split_steps_equal_mj_step(setup):
    *_, ref, ch, morph = setup
    m = ch.model
    smp = sample_reference(ch, ref, 0.0, 0.05)
    a, b = mujoco.MjData(m), mujoco.MjData(m)
    for d in (a, b):
        d.qpos[:], d.qvel[:] = smp.qpos[0], smp.qvel[0]
        d.ctrl[:] = 5.0
        mujoco.mj_forward(m, d)
    for _ in range(20):
        mujoco.mj_step(m, a)
        mujoco.mj_step1(m, b)
        mujoco.mj_step2(m, b)
    np.testing.assert_array_equal(a.qpos, b.qpos)


def test_settings_are_validated():
    with pytest.raises(ParameterError, match="joint_stiffness"):
        ControllerSettings(joint_stiffness=-1).validate()
    with pytest.raises(ParameterError, match="normalise"):
        ControllerSettings(normalise="height").validate()
    with pytest.raises(ParameterError, match="controller mode"):
        ControllerSettings(mode="magic").validate()
    with pytest.raises(ParameterError, match="root_frequency_hz"):
        ControllerSettings(root_frequency_hz=0.0).validate()
    with pytest.raises(ParameterError, match="contact timeconst"):
        ContactSettings(timeconst_s=5.0).validate()
