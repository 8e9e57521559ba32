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
         ("range", RANGE_TYPES), ("scan", SCAN_TYPES), ("tf_static", {"tf2_msgs/TFMessage"}),
         ("ground_truth", None))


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


class _DecodeSampler:
    """``scan_log``'s ``on_channel`` for ``rirl info``: decodes up to ``SAMPLE`` messages of
    each channel and counts those that fail, by channel id."""

    def __init__(self):
        self.tried: Counter = Counter()
        self.failed: Counter = Counter()
        self.reasons: dict[int, str] = {}

    def on_channel(self, ch, schema):
        dec, why = _decoder_for(ch, schema)
        if dec is None:
            self.reasons[ch.id] = why
            return None
        tried, failed, reasons = self.tried, self.failed, self.reasons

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

    def status(self, cid: int, messages: int) -> str:
        """decodable, partly decodable, undecodable or no messages."""
        if cid in self.reasons and self.tried[cid] == 0:
            return "undecodable"
        if self.failed[cid]:
            return "undecodable" if self.failed[cid] == self.tried[cid] else "partly decodable"
        return "decodable" if messages else "no messages"


def describe_log(path: str | Path, topics: TopicsConfig | None = None) -> dict:
    """A JSON-ready description of one log. Raises ``UserError`` for a file that is not MCAP."""
    sampler = _DecodeSampler()
    report = scan_log(path, sampler.on_channel)
    channels = _channel_rows(report, sampler)
    rirl = _rirl_topics(channels, topics or TopicsConfig())
    lo, hi = report.time_range
    return {
        "path": str(path), "size": report.size, "sha256": sha256_file(path),
        "profile": report.header.get("profile", ""), "library": report.header.get("library", ""),
        "messages": report.messages,
        "start_ns": lo, "end_ns": hi,
        "duration_s": (hi - lo) / 1e9 if lo is not None else 0.0,
        "channels": channels,
        "metadata": report.metadata,
        "attachments": report.attachments,
        "health": _health(report),
        "rirl": {"topics": rirl, "true_reward": _true_reward(report.metadata),
                 "would_ingest": bool(rirl["sound"]["usable"] or rirl["audio"]["usable"]),
                 "other_channels": _other_channels(channels, rirl)},
    }


def _channel_rows(report, sampler: _DecodeSampler) -> list[dict]:
    """One row per channel, by id: topic, type, encodings, messages, decodability."""
    channels = []
    for cid in sorted(report.channels):
        ch = report.channels[cid]
        sc = report.schemas.get(ch.schema_id)
        n = report.messages_by_channel.get(cid, 0)
        channels.append({
            "id": cid, "topic": ch.topic, "type": sc.name if sc else "",
            "schema_encoding": sc.encoding if sc else "",
            "message_encoding": ch.message_encoding, "messages": n,
            "status": sampler.status(cid, n), "reason": sampler.reasons.get(cid, ""),
            "checked": sampler.tried[cid], "failed": sampler.failed[cid],
        })
    return channels


def _rirl_topics(channels: list[dict], topics: TopicsConfig) -> dict:
    """Per role: the configured topic, whether the log has it, and whether an ingest could
    use it (a type rirl reads, messages that decode)."""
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
    return rirl


def _other_channels(channels: list[dict], rirl: dict) -> list[dict]:
    """Decodable channels of a type a role reads, under another topic than the role's: what
    ``--set topics.ROLE=TOPIC`` would use (a sound-level node's Float32, an
    ``audio_common_msgs`` audio stream, a LaserScan, ...)."""
    out = []
    for role, types in ROLES:
        if types is None or rirl[role]["usable"]:
            continue
        for c in channels:
            if (ros2.normalise_type(c["type"]) in types and c["topic"] != rirl[role]["topic"]
                    and c["status"] in ("decodable", "partly decodable")):
                out.append({"role": role, "topic": c["topic"], "type": c["type"],
                            "messages": c["messages"]})
    return out


def _true_reward(metadata: list[dict]) -> dict | None:
    """The reward the last ``rirl`` metadata record names (None if it is not JSON)."""
    reward = None
    for m in metadata:
        if m["name"] == "rirl" and "reward" in m["data"]:
            try:
                reward = json.loads(m["data"]["reward"])
            except ValueError:
                reward = None
    return reward


def _health(report) -> dict:
    stats = report.statistics
    return {
        "healthy": report.healthy, "chunks": report.chunks, "bad_chunks": len(report.bad_chunks),
        "chunks_without_crc": report.chunks_without_crc,
        "messages_lost": report.lost_messages, "truncated": report.truncated,
        "summary_present": report.summary_present, "data_crc_ok": report.data_crc_ok,
        "statistics_message_count": stats["message_count"] if stats else None,
        "problems": report.problems(),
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
    summary = "present" if h["summary_present"] else "absent"
    truncated = ", truncated" if h["truncated"] else ""
    lines = [
        f"file:        {d['path']} ({d['size']} bytes)",
        f"library:     {d['library'] or '-'} (profile {d['profile'] or '-'})",
        f"messages:    {d['messages']}",
        f"start:       {_ts(d['start_ns'])}",
        f"end:         {_ts(d['end_ns'])}",
        f"duration:    {d['duration_s']:.3f} s",
        f"health:      {health}; CRCs {_crc_text(h)}, summary {summary}{truncated}",
        "channels:",
    ]
    width = max([len(c["topic"]) for c in d["channels"]] + [5])
    for c in d["channels"]:
        why = f" ({c['reason']})" if c["reason"] and c["status"] != "decodable" else ""
        lines.append(f"  ({c['id']}) {c['topic']:<{width}}  {c['messages']:>8} msgs  "
                     f"{c['type'] or '-'} [{c['message_encoding']}/{c['schema_encoding'] or '-'}]"
                     f"  {c['status']}{why}")
    if not d["channels"]:
        lines.append("  (none)")
    lines.append(f"metadata:    {', '.join(m['name'] for m in d['metadata']) or '-'}")
    for a in d["attachments"]:
        lines.append(f"attachment:  {a['name']} ({a['media_type']}, {a['size']} bytes)")
    lines.append("rirl:")
    for role, r in d["rirl"]["topics"].items():
        if not r["present"]:
            state = "absent"
        else:
            state = "used" if r["usable"] else f"present but unusable ({r['type']})"
        lines.append(f"  {role:<13} {r['topic']:<28} {state}")
    if d["rirl"]["true_reward"] is not None:
        rew = ", ".join(f"{k}={v:g}" for k, v in d["rirl"]["true_reward"].items())
        lines.append(f"  true reward   {rew}")
    others = d["rirl"].get("other_channels", [])
    for o in others:
        lines.append(f"  {o['role']:<13} {o['topic']:<28} could be used: --set "
                     f"topics.{o['role']}={o['topic']} ({o['type']}, {o['messages']} msgs)")
    ingest = "possible" if d["rirl"]["would_ingest"] else "not possible: no usable sound topic"
    if not d["rirl"]["would_ingest"] and any(o["role"] in ("sound", "audio") for o in others):
        ingest += " under these topic names (see the --set above)"
    lines.append(f"  ingest        {ingest}")
    return "\n".join(lines)
