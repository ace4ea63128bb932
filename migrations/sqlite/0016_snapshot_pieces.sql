-- A saved map in pieces: the global map's first, then one per robot, each
-- stored in parts of its own. A robot unchanged since a save (the same edit
-- stamp) is not stored again: its piece names the parts of the snapshot
-- that stored it first (`origin`). So parts may outlive their snapshot's
-- row: `snapshot_parts` no longer references `snapshots`, and a part goes
-- once no piece names it. Each piece has its own XXH3-128 checksum, which
-- takes the place of the snapshot's.
CREATE TABLE snapshot_pieces (
    ingest_order INTEGER NOT NULL REFERENCES snapshots(ingest_order),
    piece        INTEGER NOT NULL,
    -- NULL: the global map's piece.
    robot        TEXT,
    -- The robot's edit stamp when it was saved (0 for the global map's).
    edit         INTEGER NOT NULL,
    origin       INTEGER NOT NULL,
    first_part   INTEGER NOT NULL,
    last_part    INTEGER NOT NULL,
    size         INTEGER NOT NULL,
    checksum     BLOB NOT NULL,
    PRIMARY KEY (ingest_order, piece)
);
CREATE INDEX snapshot_pieces_origin ON snapshot_pieces (origin);
CREATE INDEX snapshot_pieces_robot ON snapshot_pieces (robot, edit);

CREATE TABLE snapshot_parts_new (
    ingest_order INTEGER NOT NULL,
    part         INTEGER NOT NULL,
    bytes        BLOB NOT NULL,
    PRIMARY KEY (ingest_order, part)
);
INSERT INTO snapshot_parts_new SELECT ingest_order, part, bytes FROM snapshot_parts;
DROP TABLE snapshot_parts;
ALTER TABLE snapshot_parts_new RENAME TO snapshot_parts;

-- A snapshot stored before: one piece of all its parts.
INSERT INTO snapshot_pieces (ingest_order, piece, robot, edit, origin, first_part, last_part, size, checksum)
SELECT s.ingest_order, 0, NULL, 0, s.ingest_order, 0,
       COALESCE((SELECT MAX(p.part) FROM snapshot_parts p WHERE p.ingest_order = s.ingest_order), -1),
       s.size, s.checksum
FROM snapshots s;
ALTER TABLE snapshots DROP COLUMN checksum;
