-- A node version's key is (robot, from_version, node) instead of (robot,
-- node, from_version): the same columns, so the same rows are unique, but a
-- delta's new rows now go side by side at the end of its robot's range of
-- the key instead of each beside its node's earlier versions, one page
-- apiece. At 64 robots that was most of what a commit wrote to the WAL.
-- The key leads with (robot, from_version), so the index on those two
-- (`node_versions_by_version`) goes. SQLite cannot change a table's key in
-- place: the table is copied.

CREATE TABLE node_versions_by_key (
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
    -- The feature merged with: little-endian f32, empty for a coded node
    -- (its code decoded is its feature).
    feature      BLOB NOT NULL,
    PRIMARY KEY (robot, from_version, node)
);
INSERT INTO node_versions_by_key
    SELECT robot, node, from_version, to_version, x, y, z, sx, sy, sz, label, code, feature
    FROM node_versions ORDER BY robot, from_version, node;
DROP TABLE node_versions;
ALTER TABLE node_versions_by_key RENAME TO node_versions;
CREATE INDEX node_versions_by_end ON node_versions (robot, to_version) WHERE to_version IS NOT NULL;
CREATE INDEX node_versions_open ON node_versions (robot, node) WHERE to_version IS NULL;
