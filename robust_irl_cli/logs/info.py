"""``rirl info``: what ``mcap info`` would say about a log, plus what rirl sees in it.

:func:`describe_log` makes one pass (the salvaging reader of :mod:`mcap_read`), decodes
up to ``SAMPLE`` messages of every channel to tell whether it is decodable, and reports:
library and profile, time span, per-topic type, encodings and count, metadata,
attachments, health (CRC checks, summary, truncation), which topics an ingest under the
given topics config would use, and the true reward when the log carries one.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from ..hashing import sha256_file
from ..settings import TopicsConfig
from . import ros2
from .collect import AUDIO_INFO_TYPES, AUDIO_TYPES, RANGE_TYPES, SCAN_TYPES, SOUND_TYPES
from .mcap_read import scan_log

SAMPLE = 1000
ROLES = (("sound", SOUND_TYPES), ("audio", AUDIO_TYPES), ("audio_info", AUDIO_INFO_TYPES),
         ("range", RANGE_TYPES), ("scan", SCAN_TYPES), ("ground_truth", None))


def _decoder_for(ch, schema):
    """(decode function, reason it cannot decode)."""
    enc = ch.message_encoding
    if enc == "json":
        return (lambda data: json.loads(bytes(data))), ""
    if enc != "cdr":
        return None, f"unknown message encoding {enc!r}"
    if schema is None:
        return None, "no schema"
    if schema.encoding != "ros2msg":
        return None, f"schema encoding {schema.encoding!r} not supported"
    try:
        mt = ros2.MessageType.from_definition(schema.name, schema.data.decode("utf-8", "replace"))
    except (ros2.UnsupportedType, ValueError) as exc:
        return None, str(exc)
    return (lambda data: mt.decode(bytes(data))), ""


def describe_log(path: str | Path, topics: TopicsConfig | None = None) -> dict:
    """A JSON-ready description of one log. Raises ``UserError`` for a file that is not MCAP."""
    topics = topics or TopicsConfig()
    tried: Counter = Counter()
    failed: Counter = Counter()
    reasons: dict[int, str] = {}

    def on_channel(ch, schema):
        dec, why = _decoder_for(ch, schema)
        if dec is None:
            reasons[ch.id] = why
            return None

        def h(t, pt, data):
            if tried[ch.id] >= SAMPLE:
                return
            tried[ch.id] += 1
            try:
                dec(data)
            except (ros2.DecodeError, ValueError, KeyError):
                failed[ch.id] += 1
                reasons.setdefault(ch.id, "payloads do not match the definition")

        return h

    report = scan_log(path, on_channel)
    channels = []
    for cid in sorted(report.channels):
        ch = report.channels[cid]
        sc = report.schemas.get(ch.schema_id)
        n = report.messages_by_channel.get(cid, 0)
        if cid in reasons and tried[cid] == 0:
            status = "undecodable"
        elif failed[cid]:
            status = "undecodable" if failed[cid] == tried[cid] else "partly decodable"
        else:
            status = "decodable" if n else "no messages"
        channels.append({
            "id": cid, "topic": ch.topic, "type": sc.name if sc else "", "schema_encoding": sc.encoding if sc else "",
            "message_encoding": ch.message_encoding, "messages": n, "status": status,
            "reason": reasons.get(cid, ""), "checked": tried[cid], "failed": failed[cid],
        })
    lo, hi = report.time_range
    rirl = {}
    for role, types in ROLES:
        topic = getattr(topics, role)
        match = [c for c in channels if c["topic"] == topic]
        if not match:
            rirl[role] = {"topic": topic, "present": False, "usable": False}
            continue
        c = match[0]
        tname = ros2.normalise_type(c["type"])
        ok_type = (c["message_encoding"] == "json") if types is None else (tname in types)
        usable = ok_type and c["status"] in ("decodable", "no messages", "partly decodable")
        rirl[role] = {"topic": topic, "present": True, "type": c["type"], "usable": usable,
                      "messages": c["messages"]}
    reward = None
    for m in report.metadata:
        if m["name"] == "rirl" and "reward" in m["data"]:
            try:
                reward = json.loads(m["data"]["reward"])
            except ValueError:
                reward = None
    stats = report.statistics
    return {
        "path": str(path), "size": report.size, "sha256": sha256_file(path),
        "profile": report.header.get("profile", ""), "library": report.header.get("library", ""),
        "messages": report.messages,
        "start_ns": lo, "end_ns": hi,
        "duration_s": (hi - lo) / 1e9 if lo is not None else 0.0,
        "channels": channels,
        "metadata": report.metadata,
        "attachments": report.attachments,
        "health": {
            "healthy": report.healthy, "chunks": report.chunks, "bad_chunks": len(report.bad_chunks),
            "chunks_without_crc": report.chunks_without_crc,
            "messages_lost": report.lost_messages, "truncated": report.truncated,
            "summary_present": report.summary_present, "data_crc_ok": report.data_crc_ok,
            "statistics_message_count": stats["message_count"] if stats else None,
            "problems": report.problems(),
        },
        "rirl": {"topics": rirl, "true_reward": reward,
                 "would_ingest": bool(rirl["sound"]["usable"] or rirl["audio"]["usable"])},
    }


def _ts(ns) -> str:
    if ns is None:
        return "-"
    import datetime as _dt

    return _dt.datetime.fromtimestamp(ns / 1e9, tz=_dt.UTC).strftime("%Y-%m-%d %H:%M:%S.%f UTC")


def _crc_text(h: dict) -> str:
    if h["bad_chunks"] or h["data_crc_ok"] is False:
        return "FAILED"
    if h["chunks"] and h["chunks_without_crc"] == h["chunks"]:
        return "absent (damage would go unnoticed)"
    if h["chunks_without_crc"]:
        return f"ok ({h['chunks_without_crc']} chunks without CRC)"
    return "ok"


def format_text(d: dict) -> str:
    h = d["health"]
    health = "healthy" if h["healthy"] else "DAMAGED: " + "; ".join(h["problems"])
    lines = [
        f"file:        {d['path']} ({d['size']} bytes)",
        f"library:     {d['library'] or '-'} (profile {d['profile'] or '-'})",
        f"messages:    {d['messages']}",
        f"start:       {_ts(d['start_ns'])}",
        f"end:         {_ts(d['end_ns'])}",
        f"duration:    {d['duration_s']:.3f} s",
        f"health:      {health}; CRCs {_crc_text(h)}, "
        f"summary {'present' if h['summary_present'] else 'absent'}{', truncated' if h['truncated'] else ''}",
        "channels:",
    ]
    width = max([len(c["topic"]) for c in d["channels"]] + [5])
    for c in d["channels"]:
        why = f" ({c['reason']})" if c["reason"] and c["status"] != "decodable" else ""
        lines.append(f"  ({c['id']}) {c['topic']:<{width}}  {c['messages']:>8} msgs  {c['type'] or '-'} "
                     f"[{c['message_encoding']}/{c['schema_encoding'] or '-'}]  {c['status']}{why}")
    if not d["channels"]:
        lines.append("  (none)")
    lines.append(f"metadata:    {', '.join(m['name'] for m in d['metadata']) or '-'}")
    for a in d["attachments"]:
        lines.append(f"attachment:  {a['name']} ({a['media_type']}, {a['size']} bytes)")
    lines.append("rirl:")
    for role, r in d["rirl"]["topics"].items():
        state = "absent" if not r["present"] else ("used" if r["usable"] else f"present but unusable ({r['type']})")
        lines.append(f"  {role:<13} {r['topic']:<28} {state}")
    if d["rirl"]["true_reward"] is not None:
        rew = ", ".join(f"{k}={v:g}" for k, v in d["rirl"]["true_reward"].items())
        lines.append(f"  true reward   {rew}")
    lines.append(f"  ingest        {'possible' if d['rirl']['would_ingest'] else 'not possible: no usable sound topic'}")
    return "\n".join(lines)
