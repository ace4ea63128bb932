-- Saved team maps: restart and time travel load the latest one at or before
-- the time asked and replay only the deltas after it. A snapshot is the map
-- right after the delta `ingest_order` (and every one before it), stored in
-- the same transaction as that delta (or at shutdown, after the last one).

CREATE TABLE snapshots (
    ingest_order INTEGER PRIMARY KEY REFERENCES deltas(ingest_order),
    -- What it was made under (saved form, build, thresholds, matching
    -- codec): a map of another basis is not loaded.
    basis        TEXT NOT NULL,
    -- SHA-256 chain over the content hashes of every delta it holds, in
    -- order (d = SHA-256(d_before || content_hash)): checked on load
    -- against the deltas stored.
    digest       BLOB NOT NULL,
    -- XXH3-128 of the saved bytes (its parts joined), little-endian.
    checksum     BLOB NOT NULL,
    size         INTEGER NOT NULL,
    -- The latest received_at of the deltas it holds: it serves a time
    -- travel to any time from then on.
    received_by  TEXT NOT NULL,
    created_at   TEXT NOT NULL
);

-- The saved bytes, in parts (SQLite caps one value at 1 GB).
CREATE TABLE snapshot_parts (
    ingest_order INTEGER NOT NULL REFERENCES snapshots(ingest_order),
    part         INTEGER NOT NULL,
    bytes        BLOB NOT NULL,
    PRIMARY KEY (ingest_order, part)
);
