//! End-to-end: the real server on port 0 with a fresh SQLite file (or, with
//! `scripts/with-postgres`, a PostgreSQL database of its own), driven
//! through the client. One binary, one module per concern.

mod access;
mod alignment_history;
mod ann;
mod backup;
mod conformance;
mod fail_closed;
mod full_disk;
mod manifests;
mod maps;
mod merge;
mod openapi;
mod postgres;
mod python_client;
mod rejections;
mod retention;
mod snapshots;
mod text_queries;
mod tiers;
mod timeline;
mod unchanged;
mod upgrade;
mod versions_and_grpc;
mod wal;
mod web_map;
