"""What the MCAP reader (:mod:`uwbcli.io.mcap_read`) learned besides the messages (topics, damage, truncation), a
module of its own: every range log read carries a :class:`McapReadState` (:class:`uwbcli.io.rangelog.RangeLogInfo`),
a CSV read an empty one, and that should not load the MCAP reader."""

from __future__ import annotations

from uwbcli.model.record import Record


class TopicInfo(Record):
    """One topic of the file as its channel record declares it, and how many messages it carried."""

    topic: str
    schema: str = ""
    schema_encoding: str = ""
    message_encoding: str = ""
    messages: int = 0

    def __init__(self, topic: str, schema: str = "", schema_encoding: str = "", message_encoding: str = "",
                 messages: int = 0) -> None:
        self.topic = topic
        self.schema = schema
        self.schema_encoding = schema_encoding
        self.message_encoding = message_encoding
        self.messages = messages


class McapDamage(Record):
    """A part of the file that could not be read: a skipped chunk or record, or the unframed rest."""

    offset: int  # byte offset of the record in the file
    reason: str
    chunk: int | None = None  # the chunk's number in the file, 1-based (None: not a chunk)
    start_ns: int | None = None  # the chunk's declared log-time range
    end_ns: int | None = None
    lost: dict[str, int] | None = None  # messages lost per topic, from the message indexes (empty: unknown)
    rest_lost: bool = False  # nothing after this record could be read
    file: str | None = None  # the file's name, in a bag directory of several

    def __init__(self, offset: int, reason: str, chunk: int | None = None, start_ns: int | None = None,
                 end_ns: int | None = None, lost: dict[str, int] | None = None, rest_lost: bool = False,
                 file: str | None = None) -> None:
        self.offset = offset
        self.reason = reason
        self.chunk = chunk
        self.start_ns = start_ns
        self.end_ns = end_ns
        self.lost = lost
        self.rest_lost = rest_lost
        self.file = file

    def describe(self, total_chunks: int = 0, epochs_topic: str | None = None) -> str:
        """One line: what was damaged, where, why and what it cost (the messages on ``epochs_topic`` counted
        as epochs)."""
        in_file = f" of {self.file}" if self.file is not None else ""
        if self.chunk is not None:
            of = f" of {total_chunks}" if total_chunks and self.file is None else ""  # the count is the files'
            what = f"chunk {self.chunk}{of} at byte {self.offset}{in_file}"
            if self.start_ns is not None and self.end_ns is not None:
                what += f" (log time {self.start_ns / 1e9:.3f} .. {self.end_ns / 1e9:.3f} s)"
        else:
            what = f"record at byte {self.offset}{in_file}"
        if self.rest_lost:
            return f"damaged {what}: {self.reason}: the rest of the file could not be read"
        if not self.lost:  # a chunk without message indexes after it
            cost = "an unknown number of messages lost (no message index)"
        elif epochs_topic is not None:
            epochs = self.lost.get(epochs_topic, 0)
            other = sum(self.lost.values()) - epochs
            cost = f"{epochs} epochs lost" + (f" (and {other} messages on other topics)" if other else "")
        else:
            total = sum(self.lost.values())
            per = ", ".join(f"{n} on {topic}" for topic, n in self.lost.items())
            cost = f"{total} messages lost ({per})"
        return f"damaged {what}: {self.reason}: skipped, {cost}"


class McapReadState(Record):
    """What the reader learned besides the messages: header library, metadata, topics, damage, truncation."""

    library: str | None = None
    metadata: dict[str, dict[str, str]]
    truncated: bool = False  # the stream ended inside a record or before its data end (a crash, a cut pipe)
    complete: bool = False  # the end of the data section was reached
    chunks: int = 0
    damage: list[McapDamage]
    topics: dict[str, TopicInfo]
    orphans: int = 0  # messages on a channel whose channel record was never read (lost in damage)
    cut_at: int | None = None  # truncated: the bytes of complete records, from the file's start
    last_log_ns: int | None = None  # the last complete chunk's (or message's) log time
    schema_texts: dict[str, tuple[str, str]]  # a ROS schema's encoding and text, by name (rosbag_cut's types)
    cut_file: str | None = None  # truncated, in a bag directory of several files: the cut one's name

    def __init__(self, library: str | None = None, metadata: dict[str, dict[str, str]] | None = None,
                 truncated: bool = False, complete: bool = False, chunks: int = 0,
                 damage: list[McapDamage] | None = None, topics: dict[str, TopicInfo] | None = None,
                 orphans: int = 0, cut_at: int | None = None, last_log_ns: int | None = None,
                 schema_texts: dict[str, tuple[str, str]] | None = None, cut_file: str | None = None) -> None:
        self.library = library
        self.metadata = {} if metadata is None else metadata
        self.truncated = truncated
        self.complete = complete
        self.chunks = chunks
        self.damage = [] if damage is None else damage
        self.topics = {} if topics is None else topics
        self.orphans = orphans
        self.cut_at = cut_at
        self.last_log_ns = last_log_ns
        self.schema_texts = {} if schema_texts is None else schema_texts
        self.cut_file = cut_file

    def cut_warning(self) -> str | None:
        """One line when the stream was cut short: where, and what was kept (None if it was not)."""
        if not self.truncated:
            return None
        at = f" at byte {self.cut_at}" if self.cut_at is not None else ""
        at += f" of {self.cut_file}" if self.cut_file is not None else ""
        kept = sum(t.messages for t in self.topics.values())
        last = f", the last at log time {self.last_log_ns / 1e9:.3f} s" if self.last_log_ns is not None and kept else ""
        return (f"the file is cut short{at} (a crash or a cut pipe): every complete chunk was read ({kept} messages "
                f"kept{last})")

    @property
    def damaged(self) -> bool:
        return bool(self.damage) or self.orphans > 0

    def warnings(self) -> list[str]:
        """One line per damaged part, and one for orphaned messages; truncation is reported apart."""
        lines = [d.describe(self.chunks) for d in self.damage]
        if self.orphans:
            lines.append(f"{self.orphans} messages on channels whose channel record was lost in the damage: skipped")
        return lines
