"""Marker labels: subject prefixes stripped, repeated labels kept distinct."""

from __future__ import annotations

from collections import Counter

__all__ = ["clean_labels"]


def clean_labels(raw_labels: list[str] | tuple[str, ...]) -> tuple[tuple[str, ...], list[str]]:
    """Return unique, prefix-free labels for ``raw_labels`` and the warnings to report.

    Vicon writes ``SUBJECT:LABEL`` when a subject is named; the prefix is dropped (the raw
    label is kept by the caller).  Blank labels become ``POINT<n>`` (1-based).  A label
    that occurs more than once keeps its first occurrence as is, the others become
    ``LABEL#2``, ``LABEL#3``..., and one warning per repeated label says so.
    """
    stripped = []
    for i, raw in enumerate(raw_labels):
        label = raw.strip()
        if ":" in label:
            label = label.rsplit(":", 1)[1].strip()
        stripped.append(label or f"POINT{i + 1}")
    if len(set(stripped)) == len(stripped):
        return tuple(stripped), []  # no label repeated (the usual case): kept as they are
    counts = Counter(stripped)
    seen: Counter[str] = Counter()
    taken = set(stripped)
    out: list[str] = []
    warnings: list[str] = []
    for label in stripped:
        seen[label] += 1
        if seen[label] == 1:
            out.append(label)
            continue
        n = seen[label]
        candidate = f"{label}#{n}"
        while candidate in taken:
            n += 1
            candidate = f"{label}#{n}"
        taken.add(candidate)
        out.append(candidate)
    for label, count in counts.items():
        if count > 1:
            where = [i + 1 for i, s in enumerate(stripped) if s == label]
            warnings.append(
                f"marker label {label!r} appears {count} times (points {where}); "
                f"kept distinct as {[out[i - 1] for i in where]}"
            )
    return tuple(out), warnings
