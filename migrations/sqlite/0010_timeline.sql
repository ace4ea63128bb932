-- The timeline: each delta's change to the global map (its nodes as they
-- became, those removed, edges in and out), and now and then the whole map
-- as it stood right after a delta, so that the map at a past time is the
-- newest view by then plus the changes after it, read without a rebuild.
-- Deltas stored before this migration have no change: a look back over
-- them rebuilds the map from the deltas instead.

CREATE TABLE map_changes (
    ingest_order INTEGER PRIMARY KEY REFERENCES deltas(ingest_order),
    -- postcard bytes (`store::timeline`); empty: the delta changed nothing.
    bytes        BLOB NOT NULL
);

CREATE TABLE map_views (
    ingest_order INTEGER PRIMARY KEY REFERENCES deltas(ingest_order),
    -- The latest received_at of the deltas it holds (as for snapshots).
    received_by  TEXT NOT NULL,
    -- postcard bytes (`store::timeline`): every node and edge.
    bytes        BLOB NOT NULL
);
