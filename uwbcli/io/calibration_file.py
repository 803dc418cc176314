"""Calibration table (JSON), format ``uwb-calibration/1`` (docs/formats.md):

    {"format": "uwb-calibration/1",
     "model": "measured = (1 + scale_factor_error) * true + bias_m",
     "channels": [{"tag": "T0", "anchor": "A0", "scale_factor_error": 0.00744, "bias_m": 0.25933,
                   "samples": 712, "points": 10,
                   "before": {"mean_m": 0.2184, "std_m": 0.1138}, "after": {"mean_m": 0.0, "std_m": 0.1130}}],
     "common_bias_m": 0.41}
"""

from __future__ import annotations

import math
from typing import Any

from uwbcli.errors import UwbError
from uwbcli.io.jsonfile import read_json, write_json
from uwbcli.model import FORMAT, MODEL_TEXT, CalibrationTable, ChannelCalibration, ErrorStats, check_id

_CHANNEL_KEYS = {"tag", "anchor", "scale_factor_error", "bias_m", "samples", "points", "before", "after"}


def _finite(value: Any, source: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UwbError(f"{value!r} is not a finite number", source=source, field=where)
    if abs(value) > 1e12:
        raise UwbError(f"{value!r} is out of range (|x| <= 1e12)", source=source, field=where)
    return float(value)


def _count(value: Any, source: str, where: str) -> int:
    if value is None:
        return 0
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise UwbError(f"{value!r} is not a non-negative integer", source=source, field=where)
    return value


def _stats(doc: Any, source: str, where: str) -> ErrorStats | None:
    if doc is None:
        return None
    if not isinstance(doc, dict):
        raise UwbError("must be an object with mean_m and std_m", source=source, field=where)
    return ErrorStats(_finite(doc.get("mean_m"), source, f"{where}.mean_m"),
                      _finite(doc.get("std_m"), source, f"{where}.std_m"))


def parse_calibration(doc: Any, source: str) -> CalibrationTable:
    if not isinstance(doc, dict):
        raise UwbError("a calibration table must be a JSON object", source=source)
    if doc.get("format") != FORMAT:
        raise UwbError(f"format must be {FORMAT!r}, found {doc.get('format')!r}", source=source, field="format")
    channels_doc = doc.get("channels")
    if not isinstance(channels_doc, list) or not channels_doc:
        raise UwbError("must be a non-empty list of channels", source=source, field="channels")
    channels = []
    seen = set()
    for i, ch in enumerate(channels_doc):
        where = f"channels[{i}]"
        if not isinstance(ch, dict):
            raise UwbError("must be an object", source=source, field=where)
        for name in ("tag", "anchor"):
            if not isinstance(ch.get(name), str) or not ch[name]:
                raise UwbError("must be a non-empty string", source=source, field=f"{where}.{name}")
            check_id(ch[name], name, source=source, field=f"{where}.{name}")
        channel = (ch["tag"], ch["anchor"])
        if channel in seen:
            raise UwbError(f"channel {channel[0]}-{channel[1]} appears twice", source=source, field=where)
        seen.add(channel)
        sf = _finite(ch.get("scale_factor_error"), source, f"{where}.scale_factor_error")
        if sf <= -1.0:
            raise UwbError("must be greater than -1", source=source, field=f"{where}.scale_factor_error")
        extra = {k: v for k, v in ch.items() if k not in _CHANNEL_KEYS}
        channels.append(ChannelCalibration(
            tag=ch["tag"], anchor=ch["anchor"], scale_factor_error=sf,
            bias_m=_finite(ch.get("bias_m"), source, f"{where}.bias_m"),
            samples=_count(ch.get("samples"), source, f"{where}.samples"),
            points=_count(ch.get("points"), source, f"{where}.points"),
            before=_stats(ch.get("before"), source, f"{where}.before"),
            after=_stats(ch.get("after"), source, f"{where}.after"),
            extra=extra,
        ))
    common = doc.get("common_bias_m")
    common = None if common is None else _finite(common, source, "common_bias_m")
    # "metadata" (what wrote the file, io/provenance.py) is not kept: a table written again gets its own
    extra = {k: v for k, v in doc.items() if k not in ("format", "model", "channels", "common_bias_m", "metadata")}
    digest, site_file = _fitted_site(doc.get("metadata"))
    return CalibrationTable(channels=channels, common_bias_m=common, extra=extra, source=source,
                            site_sha256=digest, site_file=site_file)


def _fitted_site(metadata: Any) -> tuple[str | None, str | None]:
    """The SHA-256 and file name of the site the table was fitted on, as ``uwb calibrate`` records them
    (io/provenance.py), or None (a hand-written or simulated table, a site too big to hash)."""
    site = metadata.get("site") if isinstance(metadata, dict) else None
    if not isinstance(site, dict):
        return None, None
    digest, name = site.get("sha256"), site.get("file")
    return (digest if isinstance(digest, str) else None), (name if isinstance(name, str) else None)


def site_mismatch_warning(table: CalibrationTable, site_path: str) -> str | None:
    """A warning line when ``table`` records the site it was fitted on and ``site_path`` is another file (its
    SHA-256 differs), else None. Not an error: the same anchors with the file reformatted differ too."""
    from uwbcli.io.provenance import file_reference

    if table.site_sha256 is None:
        return None
    digest = file_reference(site_path).get("sha256")
    if digest is None or digest == table.site_sha256:
        return None
    fitted = f"{table.site_file} " if table.site_file else ""
    return (f"{table.source}: fitted on another site, {fitted}(sha256 {table.site_sha256[:12]}), not "
            f"{site_path} (sha256 {digest[:12]}): check the table is this site's (an edit of the site's "
            "formatting alone also changes the hash)")


def read_calibration(path: str) -> CalibrationTable:
    doc, source = read_json(path)
    return parse_calibration(doc, source)


def calibration_to_dict(table: CalibrationTable) -> dict[str, Any]:
    def stats(s: ErrorStats | None) -> dict[str, float] | None:
        return None if s is None else {"mean_m": s.mean_m, "std_m": s.std_m}

    channels = []
    for c in table.channels:
        doc: dict[str, Any] = {"tag": c.tag, "anchor": c.anchor, "scale_factor_error": c.scale_factor_error,
                               "bias_m": c.bias_m, "samples": c.samples, "points": c.points}
        if c.before is not None:
            doc["before"] = stats(c.before)
        if c.after is not None:
            doc["after"] = stats(c.after)
        doc.update(c.extra)
        channels.append(doc)
    out: dict[str, Any] = {"format": FORMAT, "model": MODEL_TEXT, "channels": channels}
    if table.common_bias_m is not None:
        out["common_bias_m"] = table.common_bias_m
    out.update(table.extra)
    return out


def write_calibration(table: CalibrationTable, path: str) -> None:
    """Write atomically (a temp file renamed into place) or to ``-``; a table without channels (a static walk's,
    every channel held at 0) is an error, as :func:`read_calibration` would refuse it, and ``path`` is untouched."""
    if not table.channels:
        raise UwbError("no channel's errors could be estimated (the warnings say why): a calibration table without "
                       "channels is not written (no reader takes one)", source="<stdout>" if path == "-" else path)
    write_json(calibration_to_dict(table), path)
