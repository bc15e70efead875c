"""From raw messages to checked rows, in the one order every container gives: the loop
that `pipeline.logs.reader` runs message by message, and that the bulk MCAP path runs on
the pieces it does not read in bulk."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Mapping

from pipeline.logs.convert import Row, row_of
from pipeline.logs.physics import Physics
from pipeline.logs.source import RawMessage

__all__ = ["tie_sorted", "checked_rows", "undecoded_warnings"]


def _topic(raw: RawMessage) -> str:
    return raw.topic


def tie_sorted(raw: Iterable[RawMessage]) -> Iterator[RawMessage]:
    """Messages of equal log time ordered by topic, so every container gives one order.

    Holds back one message (or the run of messages sharing its log time) at a time."""
    held: RawMessage | None = None
    ties: list[RawMessage] | None = None
    for message in raw:
        if held is not None and message.log_time_ns == held.log_time_ns:
            if ties is None:
                ties = [held]
            ties.append(message)
            continue
        if ties is not None:
            ties.sort(key=_topic)
            yield from ties
            ties = None
        elif held is not None:
            yield held
        held = message
    if ties is not None:
        ties.sort(key=_topic)
        yield from ties
    elif held is not None:
        yield held


def checked_rows(
    raw: Iterable[RawMessage], kinds: Mapping[str, str], physics: Physics, failed: Counter[str]
) -> Iterator[tuple[str, str, int, Row]]:
    """(topic, message type, t_ns, row) of each message (of a topic in `kinds`: topic ->
    type) that reads and passes `physics`; counts in `failed` those that do not decode.

    A row is read straight from the bytes where the message has a fast reader and it
    accepts them, else from the message the library decodes."""
    check = physics.check
    for topic, log_time_ns, data, decode, fast in raw:
        msgtype = kinds[topic]
        row = fast(data) if fast is not None else None
        if row is None:
            try:
                msg = decode(data)
            except Exception:  # noqa: BLE001 - a damaged message is skipped and counted
                failed[topic] += 1
                continue
            row = row_of(msgtype, msg)
        t_ns = row[0] or log_time_ns
        row = check(topic, msgtype, t_ns, row)
        if row is None:
            continue
        yield topic, msgtype, t_ns, row


def undecoded_warnings(failed: Counter[str]) -> list[str]:
    """The warnings of the messages that could not be decoded, a line per topic."""
    return [f"{n} messages on {t} could not be decoded, skipped" for t, n in failed.items()]
