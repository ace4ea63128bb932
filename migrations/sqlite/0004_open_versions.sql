-- The current row of each node and edge, found without reading its history:
-- closing a node's row at a new version used to read every version the node
-- ever had, so ingest slowed as the database grew.
CREATE INDEX node_versions_open ON node_versions (robot, node) WHERE to_version IS NULL;
CREATE INDEX edge_versions_open ON edge_versions (robot, a, b) WHERE to_version IS NULL;

-- Since this version a coded node's `feature` is stored empty: the feature
-- is its code decoded, and replay decodes it again.
