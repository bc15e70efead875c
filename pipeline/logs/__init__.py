"""Robot logs: reading any container behind one `open_log` (as rosbags has one AnyReader),
writing them, and ingesting them into Parquet tables.

| entry point          | what                                                           | module       |
|----------------------|----------------------------------------------------------------|--------------|
| `open_log`           | open a log of any container, choose its topics, stream records | `reader`     |
| `detect_container`   | which container a path is, by its bytes                        | `containers` |
| `LogWriter`          | write a log in any container (simulator, tests)                | `writer`     |
| `write_log_tables`   | an open log into its Parquet tables, hashed as written         | `ingest`     |
| `Physics`            | the checks each message passes on the way in                   | `physics`    |

The rest is one module per concept: `types` (names and records), `convert` (messages to
rows, records and columns), `wire` (the usual messages read straight from their bytes),
`source` (the backend contract), and one backend per container (`mcap_reader`,
`rosbags_reader`, `ros1_recovery`, `db3_recovery`). A plain MCAP file with a whole
summary is ingested in bulk (`mcap_bulk`, `bulk_columns`, `bulk_kernels`: its chunks
whole, compiled loops over their bytes, the same tables as message by message). The
entry points are imported when first used, so that importing a small module of this
package stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pipeline.lazy import lazy_exports

if TYPE_CHECKING:
    from pipeline.logs.containers import detect_container
    from pipeline.logs.ingest import LogTables, log_tables, write_log_tables
    from pipeline.logs.physics import Physics
    from pipeline.logs.reader import LogReader, TopicOverride, open_log, resolve_mounts
    from pipeline.logs.types import LogMessage, TopicInfo
    from pipeline.logs.writer import FORMATS, LogWriter

__all__ = [
    "open_log",
    "LogReader",
    "TopicOverride",
    "resolve_mounts",
    "detect_container",
    "LogWriter",
    "FORMATS",
    "write_log_tables",
    "log_tables",
    "LogTables",
    "Physics",
    "LogMessage",
    "TopicInfo",
]

_MODULE_OF = {
    "open_log": "reader",
    "LogReader": "reader",
    "TopicOverride": "reader",
    "resolve_mounts": "reader",
    "detect_container": "containers",
    "LogWriter": "writer",
    "FORMATS": "writer",
    "write_log_tables": "ingest",
    "log_tables": "ingest",
    "LogTables": "ingest",
    "Physics": "physics",
    "LogMessage": "types",
    "TopicInfo": "types",
}

__getattr__, __dir__ = lazy_exports(__name__, _MODULE_OF)
