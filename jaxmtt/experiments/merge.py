"""Combine the outputs of shards (``jaxmtt run --shard k/n``) into one directory (``jaxmtt merge``).

The inputs must all hold the same configuration (hash and seed in their ``config.json``), and
every trial file of every input must match its directory's manifest; a mixed set, a damaged file
(named with the input it is in) or a trial that differs between inputs is refused before anything
is written, and a merge that fails while writing a new ``--out`` removes it. Trial files are
copied (a trial present in more than one input must have identical arrays, which the determinism
of ``jaxmtt run`` guarantees) and recorded in the output's manifest, the timing logs are
concatenated and the summary is rebuilt from all trial files.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from jaxmtt.experiments.layout import ResultsDir, read_identity
from jaxmtt.experiments.manifest import Manifest, rel_name, sha256_bytes
from jaxmtt.experiments.results import load_results, read_npz, read_timings
from jaxmtt.experiments.run import PolicyRun, summarize
from jaxmtt.experiments.storage import write_bytes


def merge_results(inputs: list[Path], out: Path) -> dict[str, Any]:
    """Merge results directories ``inputs`` into ``out`` and write its ``summary.json``.

    Args:
        inputs: Results directories of the same configuration (``out`` may be one of them).
        out: Destination directory.

    Returns:
        The merged summary document.

    Raises:
        ValueError: No inputs, an input is not a results directory, the inputs hold different
            configurations, a trial file fails its directory's manifest, a timing log is
            invalid, or two inputs disagree on a trial. Nothing is written then; a failure while
            writing a new ``out`` removes it.
    """
    if not inputs:
        raise ValueError("merge: give at least one results directory")
    unique: dict[Path, Path] = {}
    for d in inputs:  # the same directory given twice counts once
        unique.setdefault(d.resolve(), d)
    inputs = list(unique.values())
    idents = [read_identity(d) for d in inputs]
    keys = {(i["config_hash"], i["seed"]) for i in idents}
    if len(keys) > 1:
        lines = [
            f"  {d}: config_hash {i['config_hash']}, seed {i['seed']}"
            for d, i in zip(inputs, idents, strict=True)
        ]
        raise ValueError(
            "merge: the directories hold different configurations; merge only shards of one "
            "run (same scenario, epochs and seed):\n" + "\n".join(lines)
        )
    # every check before anything is written: every input's trial files against its manifest
    loaded = {d: load_results(d) for d in inputs}  # summaries as they were before the merge
    for d in inputs:
        read_timings(d)  # a bad timing line is named now, not after the copy
    first = loaded[inputs[0]]
    out_is_input = out.resolve() in unique
    sources = list(inputs)
    layout = ResultsDir(out)
    out_had_results = layout.config_path.exists() or layout.trials_dir.exists()
    if not out_is_input and out_had_results:
        # what --out already holds must be of this configuration and agree trial by trial
        _check_out(out, first.config_hash, first.seed)
        opened = {**loaded, out: load_results(out)}
        read_timings(out)
        sources.insert(0, out)
    else:
        opened = loaded
    plan: dict[tuple[str, str], tuple[Path, Path]] = {}  # (policy, name) -> (source dir, file)
    for d in sources:
        res = opened[d]
        for p in res.policies:
            for k in res.trial_ids(p):
                src = res.trial_path(p, k)
                prev_dir, prev = plan.setdefault((p, src.name), (d, src))
                if prev != src and not _same_trial(prev, src):
                    raise ValueError(
                        f"merge: trial {k} of {p!r} differs between {prev_dir} and {d}; these are "
                        "not shards of one run (nothing was written)"
                    )
    created = not os.path.lexists(out)
    try:
        _write_merge(out, inputs, opened, plan, out_is_input)
    except BaseException:
        if created and os.path.lexists(out):  # a failed merge leaves no half-written --out
            shutil.rmtree(out, ignore_errors=True)
        raise
    merged = load_results(out)
    timings = read_timings(out)
    runs = []
    for p in merged.policies:
        ids = merged.trial_ids(p)
        t = timings.get(p, {})
        runs.append(
            PolicyRun(
                p,
                ids,
                merged.ospa_fleet(p),
                compile_s=t.get("compile_s", 0.0),
                trial_s=dict(t.get("trial_s", {})),
            )
        )
    summaries = [r.summary for r in loaded.values() if r.summary]
    walls, shards, wall_sum = [], [], 0.0
    for s in summaries:  # an input that is itself a merge contributes its own shards
        ex = s.get("execution") if isinstance(s.get("execution"), dict) else {}
        walls.append(_number(s.get("wall_s")))
        if "merged_from" in ex:
            shards += list(ex.get("shards") or [])
            wall_sum += _number(ex.get("wall_s_sum"))
        else:
            shards.append(ex.get("shard"))
            wall_sum += walls[-1]
    requested = max(
        (
            int(_number(s["execution"].get("trials_requested")))
            for s in summaries
            if isinstance(s.get("execution"), dict)
        ),
        default=0,
    )
    execution = {
        "merged_from": [str(d) for d in inputs],
        "shards": shards,
        "wall_s_sum": wall_sum,
        "trials_requested": requested or None,
    }
    summary = summarize(
        merged.scenario,
        runs,
        seed=merged.seed,
        wall_s=max(walls, default=0.0),
        execution=execution,
        machine=summaries[0].get("machine") if summaries else None,
    )
    ResultsDir(out).write_summary(summary)
    return summary


def _number(v: Any) -> float:
    """A finite number from a summary field, 0.0 for anything else (null, a string)."""
    ok = isinstance(v, int | float) and not isinstance(v, bool)
    return float(v) if ok and np.isfinite(v) else 0.0


def _check_out(out: Path, config_hash: str, seed: int) -> None:
    """Refuse an ``--out`` that holds results of another configuration (without writing)."""
    if not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a directory")
    if not (out / "config.json").exists():
        raise ValueError(
            f"--out {out}: the directory holds trial files but no config.json (their "
            "configuration is unknown); use another --out"
        )
    ident = read_identity(out)
    if (ident["config_hash"], ident["seed"]) != (config_hash, seed):
        raise ValueError(
            f"--out {out}: the directory holds results of a different configuration (config_hash "
            f"{ident['config_hash']}, seed {ident['seed']}; the inputs have config_hash "
            f"{config_hash}, seed {seed}); use another --out"
        )


def _write_merge(out: Path, inputs: list[Path], loaded: dict, plan: dict, out_is_input: bool):
    """The writing half of :func:`merge_results` (everything has been checked)."""
    first = loaded[inputs[0]]
    layout = ResultsDir(out)
    if not out_is_input:
        layout.claim(first.scenario, first.seed, force=False, hint="another --out")
    manifest = Manifest(out, first.config_hash)
    for (p, name), (d, src) in plan.items():
        dst = layout.policy_dir(p) / name
        if os.path.lexists(dst):
            continue  # the same trial, already checked
        data = src.read_bytes()
        entry = loaded[d].manifest.get(rel_name(d, src))
        if entry is None or sha256_bytes(data) != entry.sha256:
            raise ValueError(f"merge: {src} changed while merging; nothing more was copied")
        manifest.record(rel_name(out, dst), data)
        write_bytes(dst, data)
    for d in inputs:
        src_timings = ResultsDir(d).timings_dir
        if d.resolve() == out.resolve() or not src_timings.is_dir():
            continue
        for log in sorted(src_timings.glob("*.jsonl")):
            dst = layout.timings_dir / log.name
            dst.parent.mkdir(parents=True, exist_ok=True)
            text = log.read_text()
            with open(dst, "a+") as f:
                f.seek(0, 2)
                if f.tell():  # a killed run may have left the last line unterminated
                    f.seek(f.tell() - 1)
                    if f.read(1) != "\n":
                        f.write("\n")
                f.write(text if text.endswith("\n") or not text else text + "\n")
    manifest.compact()


def _same_trial(a: Path, b: Path) -> bool:
    """Whether two trial files hold the same arrays.

    Same bytes, or else equal decoded arrays (zlib builds may compress the same data
    differently).
    """
    if a.read_bytes() == b.read_bytes():
        return True
    x, y = read_npz(a), read_npz(b)
    return x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)


def missing_trials(summary: dict[str, Any]) -> dict[str, list[int]]:
    """Per policy, the trial indices below ``trials_requested`` that have no file."""
    n = (summary.get("execution") or {}).get("trials_requested")
    if not n:
        return {}
    out = {}
    for p, d in summary["policies"].items():
        gap = sorted(set(range(n)) - set(d.get("trial_ids", [])))
        if gap:
            out[p] = gap
    return out
