-- Nodes each delta carried at each code length, as a JSON object
-- {"code length": nodes}, "0" for raw nodes: with the ladder the delta names
-- (`codec`), the tier mix `GET /v1/robots` reports. Deltas stored before this
-- migration are counted from their node rows (every node a delta carries is
-- stored as a row with from_version = the delta's seq).
ALTER TABLE deltas ADD COLUMN tier_counts TEXT;
UPDATE deltas SET tier_counts = (
    SELECT COALESCE(json_group_object(len, n), '{}') FROM (
        SELECT CAST(COALESCE(length(v.code), 0) AS TEXT) AS len, COUNT(*) AS n
        FROM node_versions v
        WHERE v.robot = deltas.robot AND v.from_version = deltas.seq
        GROUP BY len
    )
);
