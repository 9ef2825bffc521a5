"""Resynthesis speed: simulated seconds per wall-clock second (target: >= 20x real time).

subject01_walk1 (72.6 kg), two gait cycles (2.44 s) resynthesised with gaitlab's default
controller (whole-body inverse dynamics with the floor balancing the root, one contact
solve per step, :mod:`gaitlab.synthesis.whole_body`) at its 2 ms MuJoCo step, and at
1 ms.  Timed: the simulation loop alone (:func:`gaitlab.synthesis.simulation.simulate`'s
own clock, as the report's real-time factor: controller, MuJoCo steps, contact forces,
divergence checks), fastest of several runs, in wall-clock and CPU time, and the whole
job with the controller's set-up; the preparation (analysis, reference, contact-consistent
feedforward) is timed once and printed beside it.  Also printed: ``mj_step`` alone on
the same model and state (the physics' own bound on the real-time factor) and the
controller's share of a step.  ``--momentum-plan`` also runs the opt-in momentum plan
(docs/findings/resynthesis.md round 4's setting, on its centre-of-mass-holding reference,
2 ms step) in the same run, its real-time factor printed beside the default's.

    python benchmarks/bench_resynthesis.py [--runs N] [--cycles N] [--momentum-plan]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    GRF_MOT,
    GRF_XML,
    MASS_KG,
    STATIC_TRC,
    WALK_TRC,
    best_of,
    check_data,
    header,
    load_warning,
    machine,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--cycles", type=int, default=2)
    parser.add_argument("--momentum-plan", action="store_true",
                        help="also time round 4's momentum plan setting (opt-in)")
    args = parser.parse_args(argv)
    check_data()

    import mujoco
    import numpy as np

    from gaitlab.analysis.analyze import AnalysisSettings, analyze
    from gaitlab.errors import PhysicsError
    from gaitlab.io import read_capture
    from gaitlab.jobs import run_job
    from gaitlab.synthesis.controller import sample_reference
    from gaitlab.synthesis.mujoco_model import build_mujoco_model
    from gaitlab.synthesis.normalisation import Morphology
    from gaitlab.synthesis.reference import prepare_reference
    from gaitlab.synthesis.resynthesis import (
        ResynthesisSettings,
        gait_cycle_s,
        leg_length,
        source_ground_reaction,
    )
    from gaitlab.synthesis.simulation import simulate
    from gaitlab.synthesis.whole_body import WholeBodyController, contact_feedforward

    header("resynthesis: simulated seconds per wall-clock second")
    print(machine())
    warn = load_warning()
    if warn:
        print(warn)
    t0 = time.perf_counter()
    cap = read_capture(WALK_TRC, grf=GRF_MOT, external_loads=GRF_XML)
    res = run_job(analyze(cap, AnalysisSettings(mass_kg=MASS_KG, static=STATIC_TRC,
                                                plots=False)))
    t_analysis = time.perf_counter() - t0
    settings = ResynthesisSettings(cycles=args.cycles)
    t0 = time.perf_counter()
    grf, _, floor = source_ground_reaction(res)
    ref = prepare_reference(res.angles.skeleton, res.body, res.angles.q, res.time, grf, floor,
                            settings=settings.reference)
    t_reference = time.perf_counter() - t0
    duration = args.cycles * gait_cycle_s(ref)
    morph = Morphology(MASS_KG, leg_length(res.angles.skeleton, ref.q, floor))
    results = {}
    runs = [("", ref, settings.controller, h) for h in (settings.timestep_s, 0.001)]
    if args.momentum_plan:
        from gaitlab.synthesis.resynthesis import with_balance

        plan = with_balance(settings, "momentum-plan")
        plan_ref = prepare_reference(res.angles.skeleton, res.body, res.angles.q, res.time,
                                     grf, floor, settings=plan.reference)
        runs.append(("momentum plan, ", plan_ref, plan.controller, settings.timestep_s))
    for label, ref, controller, h in runs:
        key = ("plan_" if label else "") + f"{h * 1000:g}ms"
        ch = build_mujoco_model(res.angles.skeleton, res.body, ref.soles, floor,
                                contact=settings.contact, timestep_s=h)
        t0 = time.perf_counter()
        smp = sample_reference(ch, ref, float(ref.time[0]), duration)
        ff, _ = contact_feedforward(ch, smp, morph)
        t_ff = time.perf_counter() - t0

        loops = []

        def run_once(ch=ch, smp=smp, ff=ff, loops=loops, controller=controller):
            ctl = WholeBodyController(ch, smp, ff, controller, MASS_KG, morph.leg_length_m)
            try:
                sim = run_job(simulate(ch, ctl, smp))
            except PhysicsError as exc:  # timed all the same, up to the fall
                return exc
            loops.append(sim.wall_s)  # the physics loop's own clock (as the report's)
            return sim

        job = best_of(run_once, runs=args.runs)
        sim = run_once()
        if isinstance(sim, Exception):
            print(f"{label}step {h * 1000:g} ms: the controller FELL ({sim}); the time "
                  "below covers the simulation up to the fall")
            results[key] = {"fell": str(sim), "wall_s": round(job.wall_s, 4)}
            continue
        # the loop alone (controller + MuJoCo + recording + checks), fastest run; its CPU
        # time scaled by the job's CPU/wall ratio
        timing = type(job)(min(loops), job.wall_median_s,
                           min(loops) * job.cpu_s / max(job.wall_s, 1e-12), job.runs)
        # the physics alone: mj_step from the same state, no controller, the motors
        # idle, the state reset before each run so that every run steps the same motion;
        # 0.5 s of it: the uncontrolled body collapses and, tangled on the floor, becomes
        # unstable after ~0.7 s (MuJoCo then resets it with a warning)
        d = mujoco.MjData(ch.model)
        WholeBodyController(ch, smp, ff, controller, MASS_KG, morph.leg_length_m)
        steps = min(int(round(0.5 / h)), smp.n - 1)

        def steps_only(m=ch.model, d=d, steps=steps, q0=smp.qpos[0], v0=smp.qvel[0]):
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:] = q0, v0
            for _ in range(steps):
                mujoco.mj_step(m, d)

        step_t = best_of(steps_only, runs=3)
        rtf = duration / timing.wall_s
        rtf_cpu = duration / max(timing.cpu_s, 1e-12)
        bound = h * steps / step_t.wall_s
        results[key] = {
            "simulated_s": round(duration, 4), "steps": int(smp.n - 1),
            "wall_s": round(timing.wall_s, 4), "cpu_s": round(timing.cpu_s, 4),
            "realtime_factor": round(rtf, 2), "realtime_factor_cpu": round(rtf_cpu, 2),
            "job_wall_s": round(job.wall_s, 4),
            "realtime_factor_job": round(duration / job.wall_s, 2),
            "mj_step_us": round(step_t.wall_s / steps * 1e6, 1),
            "controller_share_of_step": round(1 - step_t.wall_s / steps * (smp.n - 1)
                                              / timing.wall_s, 3),
            "physics_bound_realtime_factor": round(bound, 1),
            "feedforward_s": round(t_ff, 3),
            "assist_rms_pct_bw": round(float(100 * np.sqrt(np.mean(np.sum(
                sim.assist[:, :3] ** 2, axis=1))) / (MASS_KG * 9.81)), 2),
            "pelvis_drop_max_cm": round(float(100 * np.max(smp.qpos[1:, 2] - sim.qpos[:, 2])),
                                        2)}
        print(f"{label}step {h * 1000:g} ms: {duration:.2f} s simulated in {timing.wall_s:.3f} s "
              f"wall ({timing.cpu_s:.3f} s CPU), fastest of {timing.runs}: "
              f"{rtf:.1f}x real time ({rtf_cpu:.1f}x per CPU second); target >= 20x: "
              f"{'met' if rtf >= 20 else 'NOT met'}")
        print(f"    the whole job, with the controller's set-up (reference tables, kernel "
              f"inputs): {job.wall_s:.3f} s = {duration / job.wall_s:.1f}x")
        print(f"    the controller (a compiled contact solve per step + its Python glue) takes "
              f"{100 * results[key]['controller_share_of_step']:.0f} % of "
              "the loop")
        print(f"    mj_step alone {step_t.wall_s / steps * 1e6:.1f} us/step: the physics "
              f"bounds this step at {bound:.1f}x; feedforward (inverse dynamics) "
              f"{t_ff:.3f} s once")
    if args.momentum_plan and "realtime_factor" in results.get("plan_2ms", {}):
        print(f"real time, same run: default {results['2ms'].get('realtime_factor')}x, "
              f"momentum plan {results['plan_2ms']['realtime_factor']}x (2 ms step)")
    print(f"preparation, once: analysis {t_analysis:.2f} s, reference {t_reference:.2f} s")
    print(json.dumps({"benchmark": "resynthesis", "analysis_s": round(t_analysis, 3),
                      "reference_s": round(t_reference, 3), **results}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
