-- History retention: the history up to `ingest_order` was compacted into
-- the saved map (snapshot) there, the base. Before it only one version per
-- robot per period is kept (their deltas, and the node and edge rows alive
-- at them); `digest` is the digest of every delta up to the base (the
-- deltas are gone, so a saved map after it is checked from here on), and
-- `received_by` the time before which a look back is refused.
CREATE TABLE history_base (
    id           INTEGER PRIMARY KEY CHECK (id = 1),
    ingest_order INTEGER NOT NULL,
    digest       BLOB NOT NULL,
    received_by  TEXT NOT NULL
);
