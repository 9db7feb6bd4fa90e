"""The summary table of an experiment (``jaxmtt report DIR``, options in :mod:`jaxmtt.cli.report`).

Per policy: trials; mean fleet OSPA over all epochs and over a window (``--window``; by default
the scenario's own hand-off window, t = 15..35 s for the paper's scenarios, none otherwise),
each with the 95% confidence half-width across trials (each trial's mean over the epochs is one
sample, so the interval is over independent trials); "all held", the fraction of the epochs
after t = 20 s in which every existing target is within 10 m of some agent's confirmed track
(:mod:`jaxmtt.metrics.held`), with its interval over trials; compute time per trial and per
epoch; and
the planning time per decision, estimated as the policy's time per epoch minus the base policy's
(the base policy does the same sensing, tracking and consensus without planning). Then a table of
tracking metrics (GOSPA with its localisation / missed / false parts beside OSPA, label switches
and fragmentations; :mod:`.tracking_report`), a table of search and discovery (time to first
detection, targets found and held, and with a search map its calibration; :mod:`.search_report`),
the total wall time, the machine and the JAX devices.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from jaxmtt.experiments.results import Results, read_npz, read_timings
from jaxmtt.experiments.stats import mean_ci95
from jaxmtt.types import CONFIRMED

#: The paper's hand-off window (s), where greedy is said to degrade.
HANDOFF_WINDOW = (15.0, 35.0)
#: Scenarios with a hand-off window of their own (the default ``--window`` of ``report``).
SCENARIO_WINDOWS = {"parking": HANDOFF_WINDOW, "parking-authors": HANDOFF_WINDOW}


def default_window(scenario) -> tuple[float, float] | None:
    """The report window of a scenario: its own hand-off window, clipped to the trial; or None.

    Only the paper's scenarios (:data:`SCENARIO_WINDOWS`) have one; a window that starts after
    the trial's last epoch is None.
    """
    w = SCENARIO_WINDOWS.get(scenario.name)
    if w is None:
        return None
    end = scenario.sim.period * scenario.sim.epochs
    if w[0] >= end - 1e-9:
        return None
    return (w[0], min(w[1], end))


def parse_window(text: str) -> tuple[float, float] | None:
    """``--window T0,T1`` (seconds, ``0 <= T0 < T1``) or ``none``.

    Raises:
        ValueError: Naming ``--window`` and the expected form.
    """
    if text.strip().lower() == "none":
        return None
    parts = text.split(",")
    try:
        t0, t1 = (float(v) for v in parts)
    except ValueError:
        raise ValueError(
            f"--window {text!r}: expected T0,T1 in seconds (e.g. 15,35) or none"
        ) from None
    if not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
        raise ValueError(f"--window {text!r}: need finite 0 <= T0 < T1")
    return (t0, t1)


#: "All held" is the fraction of the epochs ending after this time (s).
HELD_AFTER = 20.0

_HELD_ARRAYS = ("truth_pos", "truth_exists", "tracks_mean", "tracks_status")


def held_fractions(results: Results, policy: str, after: float = HELD_AFTER) -> np.ndarray:
    """Per trial, the fraction of the epochs ending after ``after`` s in which all targets are held.

    Held = within ``jaxmtt.metrics.held.HELD_RADIUS`` of some agent's confirmed track at the
    end of the epoch. NaN for every trial when no epoch ends after ``after``.
    """
    from jaxmtt.metrics.held import HELD_RADIUS, all_held  # imports JAX: only when reporting

    sc = results.scenario
    steps, epochs = sc.sim.steps_per_epoch, sc.sim.epochs
    late = sc.sim.period * (np.arange(epochs) + 1) > after + 1e-9
    out = []
    for k in results.trial_ids(policy):
        if not late.any():
            out.append(math.nan)
            continue
        a = read_npz(results.trial_path(policy, k), _HELD_ARRAYS)
        ends = steps * (np.arange(epochs) + 1)
        held = all_held(
            a["tracks_mean"][..., :2],
            a["tracks_status"] == CONFIRMED,
            a["truth_pos"][ends],
            a["truth_exists"][ends],
            radius=HELD_RADIUS,
        )
        out.append(float(np.mean(np.asarray(held)[late])))
    return np.asarray(out)


def _fmt_ci(mean: float, half: float) -> str:
    if math.isnan(mean):
        return "n/a"
    return f"{mean:.2f}" if math.isnan(half) else f"{mean:.2f} ± {half:.2f}"


def _fmt_pct(mean: float, half: float) -> str:
    if math.isnan(mean):
        return "n/a"
    return f"{100 * mean:.0f} %" if math.isnan(half) else f"{100 * mean:.0f} ± {100 * half:.0f} %"


def window_mask(scenario, window: tuple[float, float]) -> np.ndarray:
    """Which epochs end inside ``window`` (s), as a boolean ``[E]`` array."""
    period = scenario.sim.period
    times = period * (np.arange(scenario.sim.epochs) + 1)
    return (times >= window[0] - 1e-9) & (times <= window[1] + 1e-9)


def policy_rows(
    results: Results, window: tuple[float, float] | None = HANDOFF_WINDOW
) -> list[dict]:
    """One row of figures per policy with finished trials (canonical policy order).

    With ``window`` None the window figures are NaN.
    """
    sc = results.scenario
    in_win = window_mask(sc, window) if window else np.zeros(sc.sim.epochs, bool)
    timings = read_timings(results.root)
    rows = []
    for p in results.policies:
        ospa = results.ospa_fleet(p)
        ids = results.trial_ids(p)
        all_m, all_h = mean_ci95(ospa.mean(axis=1))
        if in_win.any():
            win_m, win_h = mean_ci95(ospa[:, in_win].mean(axis=1))
        else:
            win_m, win_h = math.nan, math.nan
        held_m, held_h = mean_ci95(held_fractions(results, p))
        tri = timings.get(p, {}).get("trial_s", {})
        secs = [tri[k] for k in ids if k in tri]
        trial_s = float(np.mean(secs)) if secs else math.nan
        rows.append(
            {
                "policy": p,
                "trials": len(ids),
                "ospa_all": float(all_m),
                "ospa_all_ci95": float(all_h),
                "ospa_window": float(win_m),
                "ospa_window_ci95": float(win_h),
                "all_held": float(held_m),
                "all_held_ci95": float(held_h),
                "trial_s": trial_s,
                "epoch_s": trial_s / sc.sim.epochs,
                "compile_s": timings.get(p, {}).get("compile_s", math.nan),
                "compile_runs_s": list(timings.get(p, {}).get("compile_runs_s", [])),
            }
        )
    base = next((r for r in rows if r["policy"] == "base"), None)
    for r in rows:
        if r["policy"] == "base":
            r["decision_s"] = 0.0
        elif base is not None and not math.isnan(base["epoch_s"]):
            r["decision_s"] = max(r["epoch_s"] - base["epoch_s"], 0.0)
        else:
            r["decision_s"] = math.nan
    return rows


def paired_differences(
    results: Results, policy: str, ref: str, window: tuple[float, float] | None = HANDOFF_WINDOW
) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-trial differences ``policy - ref`` of the mean OSPA over all epochs and the window.

    Trials are paired by index, over the trials both policies have.
    """
    in_win = (
        window_mask(results.scenario, window)
        if window
        else np.zeros(results.scenario.sim.epochs, bool)
    )
    common = sorted(set(results.trial_ids(policy)) & set(results.trial_ids(ref)))
    if not common:
        return np.zeros(0), np.zeros(0), 0
    rows = {}
    for p in (policy, ref):  # only the fleet OSPA of each file is read
        index = {k: i for i, k in enumerate(results.trial_ids(p))}
        rows[p] = results.ospa_fleet(p)[[index[k] for k in common]]
    d = rows[policy] - rows[ref]
    return d.mean(axis=1), d[:, in_win].mean(axis=1) if in_win.any() else np.zeros(0), len(common)


def report_markdown(results: Results, window: tuple[float, float] | None | str = "default") -> str:
    """The report of a results directory as Markdown.

    Args:
        results: The results.
        window: The OSPA window ``(t0, t1)`` in seconds, None for no window column, or
            ``"default"``: the scenario's own (:func:`default_window`).
    """
    sc = results.scenario
    if isinstance(window, str):
        window = default_window(sc)
    rows = policy_rows(results, window)
    s = results.summary or {}
    win_head = "" if window is None else f" mean OSPA, t = {window[0]:g}–{window[1]:g} s |"
    lines = [
        f"# Experiment report: {results.root.name}",
        "",
        f"Scenario `{sc.name}` (config hash `{results.config_hash}`), seed {results.seed}, "
        f"{sc.n_agents} agents, {sc.num_targets} targets, {sc.sim.epochs} epochs of "
        f"{sc.sim.period:g} s. Fleet OSPA (c = 40 m, p = 2: the mean over "
        "agents of each agent's OSPA), in metres; ± is the 95% confidence half-width over "
        f"trials (Student t). All held = the fraction of the epochs after t = {HELD_AFTER:g} s in "
        "which every existing target is within 10 m of some agent's confirmed track.",
        "",
        f"| policy | trials | mean OSPA, all epochs |{win_head} "
        f"all held, t > {HELD_AFTER:g} s | time per trial | time per epoch | "
        "planning per decision | compile |",
        "|---|---:|---:|" + ("" if window is None else "---:|") + "---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        dec = "n/a" if math.isnan(r["decision_s"]) else f"{r['decision_s'] * 1e3:.0f} ms"
        comp = (
            "n/a" if math.isnan(r["compile_s"]) or not r["compile_s"] else f"{r['compile_s']:.1f} s"
        )
        if len(r["compile_runs_s"]) > 1:
            comp += f" (last run {r['compile_runs_s'][-1]:.1f} s)"
        trial = "n/a" if math.isnan(r["trial_s"]) else f"{r['trial_s']:.2f} s"
        epoch = "n/a" if math.isnan(r["epoch_s"]) else f"{r['epoch_s'] * 1e3:.0f} ms"
        win = "" if window is None else f" {_fmt_ci(r['ospa_window'], r['ospa_window_ci95'])} |"
        lines.append(
            f"| {r['policy']} | {r['trials']} | {_fmt_ci(r['ospa_all'], r['ospa_all_ci95'])} |"
            f"{win} {_fmt_pct(r['all_held'], r['all_held_ci95'])} | {trial} | {epoch} | {dec} | "
            f"{comp} |"
        )
    ref = next((p for p in ("greedy", "base") if p in results.policies), None)
    others = [p for p in results.policies if p != ref]
    if ref is not None and others:
        lines += [
            "",
            f"Paired differences against `{ref}` (policy minus {ref}, per trial over the trials "
            "both have; trial k has the same truth for every policy, so pairing removes the "
            "trial-to-trial spread of the scenario). Negative = lower OSPA than "
            f"{ref}; an interval that excludes 0 is a significant difference at 95%.",
            "",
            f"| policy | pairs | Δ mean OSPA, all epochs |{win_head.replace('mean', 'Δ mean')}",
            "|---|---:|---:|" + ("" if window is None else "---:|"),
        ]
        for p in others:
            d_all, d_win, n = paired_differences(results, p, ref, window)
            win = ""
            if window is not None:
                win = f" {_fmt_ci(*mean_ci95(d_win)) if n and d_win.size else 'n/a'} |"
            lines.append(f"| {p} | {n} | {_fmt_ci(*mean_ci95(d_all)) if n else 'n/a'} |{win}")
    lines += tracking_section(results)
    lines += search_section(results)
    machine = _as_dict(s.get("machine"))
    ex = _as_dict(s.get("execution"))
    lines += [
        "",
        "Planning per decision = time per epoch minus the base policy's time per epoch (same "
        "sensing, tracking and consensus, no planning); `benchmarks/bench_decision.py` measures "
        "the decision alone. Compile = the first compilation (or cache load) of the policy's "
        "trial program recorded in this directory (later runs reuse it: numbers-only edits "
        "and resumes do not recompile).",
        "",
        f"- Total wall time: {_wall(s)}",
        f"- Execution: {_execution(ex)}",
        f"- Machine: {machine.get('cpu', 'unknown')}, {machine.get('cpu_count', '?')} cores, "
        f"{machine.get('platform', '?')}, Python {machine.get('python', '?')}",
        f"- JAX {s.get('jax_version', '?')} on {machine.get('jax_backend', '?')}: "
        f"{', '.join(map(str, machine.get('devices') or [])) or s.get('device', '?')}",
        f"- jaxmtt {s.get('jaxmtt_version', '?')}",
    ]
    return "\n".join(lines) + "\n"


def tracking_section(results: Results) -> list[str]:
    """GOSPA with its parts, OSPA, label switches and fragmentations (:mod:`.tracking_report`)."""
    from jaxmtt.experiments.tracking_report import tracking_markdown

    return tracking_markdown(results)


def search_section(results: Results) -> list[str]:
    """Time to first detection, targets found and held, map calibration (:mod:`.search_report`)."""
    from jaxmtt.experiments.search_report import search_markdown

    return search_markdown(results, after=HELD_AFTER)


def _as_dict(v: Any) -> dict[str, Any]:
    """``v`` if it is a dictionary, else ``{}`` (a summary edited by hand stays readable)."""
    return v if isinstance(v, dict) else {}


def _finite(v: Any) -> float | None:
    ok = isinstance(v, int | float) and not isinstance(v, bool)
    return float(v) if ok and math.isfinite(v) else None


def _wall(s: dict[str, Any]) -> str:
    w = _finite(s.get("wall_s"))
    if w is None:
        return "unknown"
    text = f"{w:.1f} s ({w / 60:.1f} min)"
    ex = _as_dict(s.get("execution"))
    this, loaded = _finite(ex.get("wall_s_this_run")), ex.get("trials_loaded")
    if this is not None and isinstance(loaded, int) and loaded:
        text += (
            f" for all reported trials (the last run {this:.1f} s; {loaded} trials were loaded "
            "from earlier runs)"
        )
    total = _finite(ex.get("wall_s_sum"))
    if total is not None:
        text += f"; the longest shard (all shards together: {total:.1f} s)"
    return text


def _execution(ex: dict[str, Any]) -> str:
    if "merged_from" in ex:
        n = len(ex["merged_from"]) if isinstance(ex["merged_from"], list) else "?"
        return f"merged from {n} directories (shards {ex.get('shards')})"
    if not ex:
        return "unknown"
    w = ex.get("workers")
    parts = [f"backend {ex.get('backend')}", f"{w} worker{'' if w == 1 else 's'}"]
    parts.append(f"batch {ex.get('batch')}")
    if ex.get("shard"):
        parts.append(f"shard {ex['shard']}")
    return ", ".join(parts)


def sweep_rows(
    root: str | Path, doc: dict[str, Any], window: tuple[float, float] | None
) -> list[dict[str, Any]]:
    """Per point and policy, the report's figures (:func:`policy_rows`).

    ``doc`` is the sweep's document (:func:`jaxmtt.experiments.sweep.read_sweep`). Points
    without finished trials are skipped. Each row adds the point's ``values`` and ``dir``.
    """
    from jaxmtt.experiments.results import load_results

    root = Path(root)
    rows = []
    for pt in doc["points"]:
        d = root / pt["dir"]
        if not (d / "config.json").is_file():
            continue
        results = load_results(d)
        if not results.policies:
            continue
        for r in policy_rows(results, window):
            rows.append({"dir": pt["dir"], "values": pt["values"], **r})
    return rows


def sweep_markdown(
    root: str | Path, doc: dict[str, Any], window: tuple[float, float] | None
) -> str:
    """The report of a sweep: one table row per point and policy.

    ``doc`` is the sweep's document (:func:`jaxmtt.experiments.sweep.read_sweep`).
    """
    keys = [a["key"] for a in doc["axes"]]
    rows = sweep_rows(root, doc, window)
    if not rows:
        raise ValueError(f"{root}: no sweep point has finished trials yet")
    win = "" if window is None else f"mean OSPA, t = {window[0]:g}–{window[1]:g} s | "
    lines = [
        f"# Sweep report: {Path(root).name}",
        "",
        f"{len(doc['points'])} points of {', '.join(f'`{k}`' for k in keys)}; fleet OSPA (m), "
        "± the 95% confidence half-width over trials; per point the full report is "
        "`jaxmtt report OUT/<point>`.",
        "",
        "| "
        + " | ".join(keys)
        + " | policy | trials | mean OSPA, all epochs | "
        + win
        + "all held | time per trial |",
        "|" + "---:|" * len(keys) + "---|---:|---:|" + ("---:|" if window else "") + "---:|---:|",
    ]
    for r in rows:
        vals = " | ".join(f"{r['values'][k]:g}" for k in keys)
        w = f"{_fmt_ci(r['ospa_window'], r['ospa_window_ci95'])} | " if window else ""
        trial = "n/a" if math.isnan(r["trial_s"]) else f"{r['trial_s']:.2f} s"
        lines.append(
            f"| {vals} | {r['policy']} | {r['trials']} | "
            f"{_fmt_ci(r['ospa_all'], r['ospa_all_ci95'])} | {w}"
            f"{_fmt_pct(r['all_held'], r['all_held_ci95'])} | {trial} |"
        )
    return "\n".join(lines) + "\n"
