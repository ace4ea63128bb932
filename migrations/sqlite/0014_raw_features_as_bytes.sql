-- A raw feature is kept as the wire carried it: one int8 byte per dimension
-- in `feature` and its scale here (value = byte / 127 × raw_scale), a
-- quarter of the floats. NULL: `feature` holds little-endian f32s (a JSON
-- delta's features, and every row stored before this migration).
ALTER TABLE node_versions ADD COLUMN raw_scale REAL;
