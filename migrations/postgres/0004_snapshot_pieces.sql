-- A saved map in pieces (sqlite 0016 says why): the global map's first,
-- then one per robot, each in parts of its own; a robot unchanged since a
-- save names the parts of the snapshot that stored it first (`origin`), so
-- parts may outlive their snapshot's row. Each piece has its own checksum.
CREATE TABLE snapshot_pieces (
    ingest_order BIGINT NOT NULL REFERENCES snapshots(ingest_order),
    piece        BIGINT NOT NULL,
    robot        TEXT COLLATE "C",
    edit         BIGINT NOT NULL,
    origin       BIGINT NOT NULL,
    first_part   BIGINT NOT NULL,
    last_part    BIGINT NOT NULL,
    size         BIGINT NOT NULL,
    checksum     BYTEA NOT NULL,
    PRIMARY KEY (ingest_order, piece)
);
CREATE INDEX snapshot_pieces_origin ON snapshot_pieces (origin);
CREATE INDEX snapshot_pieces_robot ON snapshot_pieces (robot, edit);

ALTER TABLE snapshot_parts DROP CONSTRAINT snapshot_parts_ingest_order_fkey;

INSERT INTO snapshot_pieces (ingest_order, piece, robot, edit, origin, first_part, last_part, size, checksum)
SELECT s.ingest_order, 0, NULL, 0, s.ingest_order, 0,
       COALESCE((SELECT MAX(p.part) FROM snapshot_parts p WHERE p.ingest_order = s.ingest_order), -1),
       s.size, s.checksum
FROM snapshots s;
ALTER TABLE snapshots DROP COLUMN checksum;
