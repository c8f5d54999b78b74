"""The JSON documents ``capaman replay --json`` writes: a replay's per-sample records with its
verdict (:func:`replay_document`), or what a diverged run recorded up to its failure
(:func:`partial_document`)."""

from __future__ import annotations

from capaman_sim.simulation.replay import DynamicReplay, ReplaySet

from .verdict import Verdict


def replay_document(replays: ReplaySet, verdict: Verdict) -> dict:
    """The document ``capaman replay --json`` writes (per-sample records and the verdict)."""
    plan, fb, ff = replays.plan, replays.feedback, replays.feedforward
    rows = [
        {
            "t": float(plan.t[i]),
            "tau_analytic": plan.tau[i].tolist(),
            "tau_inverse": replays.inverse.tau[i].tolist(),
            "tau_sim": fb.tau[i].tolist(),
            "tau_sim_ff": ff.tau[i].tolist(),
            "alpha_plan": plan.alpha[i].tolist(),
            "alpha_sim": fb.alpha[i].tolist(),
            "alpha_sim_ff": ff.alpha[i].tolist(),
            "energy_sim": float(fb.energy[i]),
            "loop_violation": float(fb.loop_violation[i]),
        }
        for i in range(len(plan.t))
    ]
    settings = {"feedback": fb.settings, "feedforward": ff.settings, "start_window": verdict.metrics["start_window"]}
    return {"summary": verdict.to_json(), "settings": settings, "samples": rows}


def partial_document(replay: DynamicReplay, message: str) -> dict:
    """What a diverged run recorded up to its failure."""
    return {
        "error": message,
        "mode": replay.mode,
        "settings": replay.settings,
        "samples": [
            {
                "t": float(replay.t[i]),
                "alpha_sim": replay.alpha[i].tolist(),
                "tau_sim": replay.tau[i].tolist(),
                "loop_violation": float(replay.loop_violation[i]),
            }
            for i in range(len(replay.t))
        ],
    }
