"""Check every trial file of a results directory against its manifest (``jaxmtt verify DIR``).

Each trial file must be a regular file whose size and SHA-256 are recorded in
``DIR/manifest.jsonl`` (see :mod:`jaxmtt.experiments.manifest`). With ``--record``, trial files
the manifest does not record (written by a jaxmtt older than the manifest, or copied in) are
decoded in full and recorded if every array decodes (each zip member's CRC-32 is checked) and
they hold exactly the arrays, shapes and dtypes of a trial of the directory's configuration.
Files that the manifest records with other bytes are never re-recorded: they are damaged, and
``jaxmtt run`` recomputes them.
"""

from __future__ import annotations

from pathlib import Path

from jaxmtt.experiments.manifest import Manifest, rel_name
from jaxmtt.experiments.results import (
    check_trial_file,
    load_results,
    read_npz,
    verification_error,
)


def verify_directory(root: str | Path, *, record: bool = False) -> tuple[int, list[str]]:
    """Check (and with ``record``, adopt) the trial files of a results directory.

    Args:
        root: The results directory.
        record: Record trial files missing from the manifest after checking them in full.

    Returns:
        ``(files that pass, recorded)``: the count of trial files that now match the manifest
        and a line per file recorded by this call.

    Raises:
        ValueError: ``root`` is not a results directory, or some trial file fails (every such
            file is named).
    """
    from jaxmtt.experiments.executor import layout_problem, trial_layout
    from jaxmtt.planning.policies import resolve_policy

    results = load_results(root, verify=False)
    root = results.root
    manifest = Manifest(root, results.config_hash)
    problems, recorded, ok = [], [], 0
    for p in results.policies:
        for k in results.trial_ids(p):
            path = results.trial_path(p, k)
            why, data = check_trial_file(root, manifest, path)
            if why is None:
                ok += 1
                continue
            if record and data is not None and why.startswith("not recorded"):
                try:
                    resolve_policy(p)  # built in, registered or an importable module:function
                except ValueError:
                    problems.append(f"{path}: {why}, and {p!r} is not a known policy")
                    continue
                try:
                    arrays = read_npz(path, data=data)
                except ValueError as exc:
                    problems.append(f"{path}: {why}, and {str(exc).removeprefix(f'{path}: ')}")
                    continue
                bad = layout_problem(arrays, trial_layout(results.scenario, p, results.seed))
                if bad is not None:
                    problems.append(f"{path}: {why}, and {bad}")
                    continue
                manifest.record(rel_name(root, path), data)
                recorded.append(f"{path}: recorded (every array decodes, with the expected layout)")
                ok += 1
                continue
            problems.append(f"{path}: {why}")
    if recorded:
        manifest.compact()
    if problems:
        raise verification_error(root, problems)
    return ok, recorded
