-- cograph's store: every accepted delta, every version of every robot's graph
-- (rows valid for versions [from_version, to_version)), and every alignment
-- decision. The in-memory global map is rebuilt from these at start.

CREATE TABLE robots (
    name       TEXT PRIMARY KEY,
    created_at TEXT NOT NULL
);

-- One row per accepted delta; ingest_order is the global order of acceptance,
-- which a rebuild replays.
CREATE TABLE deltas (
    ingest_order INTEGER PRIMARY KEY AUTOINCREMENT,
    robot        TEXT NOT NULL REFERENCES robots(name),
    seq          INTEGER NOT NULL,
    -- SHA-256 of the delta's content, so a retry is told from a conflict.
    content_hash BLOB NOT NULL,
    codec        TEXT,
    heading      REAL,
    bytes        INTEGER NOT NULL,
    -- The JSON answer given, returned again to a retry.
    receipt      TEXT NOT NULL,
    received_at  TEXT NOT NULL,
    UNIQUE (robot, seq)
);

CREATE TABLE node_versions (
    robot        TEXT NOT NULL REFERENCES robots(name),
    node         INTEGER NOT NULL,
    from_version INTEGER NOT NULL,
    -- NULL while the row is current.
    to_version   INTEGER,
    x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
    sx REAL NOT NULL, sy REAL NOT NULL, sz REAL NOT NULL,
    label        TEXT NOT NULL,
    -- The int8 code as sent, NULL for a raw node.
    code         BLOB,
    -- The feature merged with (decoded when coded): little-endian f32.
    feature      BLOB NOT NULL,
    PRIMARY KEY (robot, node, from_version)
);
CREATE INDEX node_versions_by_version ON node_versions (robot, from_version);

CREATE TABLE edge_versions (
    robot        TEXT NOT NULL REFERENCES robots(name),
    a            INTEGER NOT NULL,
    b            INTEGER NOT NULL,
    from_version INTEGER NOT NULL,
    to_version   INTEGER,
    PRIMARY KEY (robot, a, b, from_version)
);
CREATE INDEX edge_versions_by_version ON edge_versions (robot, from_version);

-- A robot aligned while the delta `ingest_order` was applied.
CREATE TABLE alignments (
    id            INTEGER PRIMARY KEY AUTOINCREMENT,
    ingest_order  INTEGER NOT NULL REFERENCES deltas(ingest_order),
    robot         TEXT NOT NULL REFERENCES robots(name),
    robot_version INTEGER NOT NULL,
    yaw           REAL NOT NULL,
    tx REAL NOT NULL, ty REAL NOT NULL, tz REAL NOT NULL,
    matched_pairs INTEGER NOT NULL,
    inliers       INTEGER NOT NULL,
    decided_at    TEXT NOT NULL
);
