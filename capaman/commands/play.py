"""``capaman play``: a recorded MCAP log summarised, rendered or re-simulated, on the log's own
model."""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any

from ..display import render_video, video_label
from ..outputs import check_outputs


def cmd_play(args: argparse.Namespace) -> int:
    from capaman_sim.recording.playback import (
        log_summary,
        model_from_log,
        open_replay_log,
        recorded_states,
        resimulate,
        resimulation_inputs,
    )

    check_outputs({"--video": args.video}, {"the log": args.log})
    if args.calibration != "nominal":
        print("capaman: note: play runs on the log's own model, whatever --calibration says", file=sys.stderr)
    log = open_replay_log(args.log)
    if args.resimulate:
        resimulation_inputs(log)  # a crafted setting is refused before anything is compiled or run
    if log.truncated:
        print(f"capaman: warning: {log.path} is truncated: {log.problem}; playing what is complete", file=sys.stderr)
    summary = log_summary(log)
    _print_summary(log, summary)
    meta = summary["metadata"]
    if args.video:
        model = model_from_log(log)
        t, qpos, _ = recorded_states(log, model)
        case = re.sub(r"^case(\d+)$", r"case \1", str(meta.get("case") or ""))  # the key case3 -> case 3
        render_video(model, t, qpos, args, video_label(case, meta.get("method")))
    if args.resimulate:
        difference = resimulate(log)
        print(
            f"  re-simulated {difference['steps_compared']} steps from the log alone: max |qpos difference| = "
            f"{difference['max_abs_qpos_difference']:.3e}, max |qvel difference| = "
            f"{difference['max_abs_qvel_difference']:.3e}"
        )
    return 0


def _print_summary(log: Any, summary: dict) -> None:
    """The log's duration, topics, attachments, recorded settings and torque agreement."""
    from validate.log_metrics import log_start_window, recorded_torque_agreement

    state_count = summary["topics"]["/capaman/state"]["messages"]
    print(
        f"{log.path}: {summary['duration']:.4f} s recorded, {state_count} steps"
        + (" (truncated)" if log.truncated else "")
    )
    for topic, info in summary["topics"].items():
        print(f"  {topic:<18} {info['messages']:7d} messages  {info['schema']}")
    print(f"  attachments: {', '.join(summary['attachments'])}")
    meta = summary["metadata"]
    if meta:
        print(
            f"  case {meta.get('case') or '-'}, method {meta.get('method', '?')}, timestep {meta.get('timestep')} s, "
            f"integrator {meta.get('integrator')}, kp {meta.get('kp')}, kv {meta.get('kv')}, "
            f"calibration {meta.get('calibration') or 'not recorded'}"
            + (f" (g = {meta['calibration_gravity']} m/s^2)" if meta.get("calibration_gravity") else "")
        )
    torque = recorded_torque_agreement(log, log_start_window(log)) if meta else None
    if torque is not None:
        after = torque["rms_rel_sim_vs_analytic"]
        after = "-" if after is None else f"{after:.2e}"
        print(
            f"  torque agreement: RMS(tau_sim - tau_analytic)/RMS(tau_analytic) = {after} after the start "
            f"window ({torque['rms_rel_sim_vs_analytic_whole']:.2e} whole run); inverse vs analytic "
            f"{torque['max_rel_inverse_vs_analytic']:.1e}; max loop violation {torque['max_loop_violation']:.1e} m"
        )
