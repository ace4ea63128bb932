-- Restart and time travel load the stored deltas a chunk at a time: the
-- rows a chunk's deltas ended (removed nodes and edges) are found by
-- (robot, to_version), which no index covered (each chunk scanned the table).

CREATE INDEX node_versions_by_end ON node_versions (robot, to_version) WHERE to_version IS NOT NULL;
CREATE INDEX edge_versions_by_end ON edge_versions (robot, to_version) WHERE to_version IS NOT NULL;
CREATE INDEX alignments_by_order ON alignments (ingest_order);
