-- Negative evidence: the cells each delta says its robot observed (packed
-- little-endian i32 pairs; NULL when the delta sent none), so a restart
-- knows every robot's explored footprint again; and, per alignment
-- decision, how many nodes its transform put where the other robot mapped
-- something else.

ALTER TABLE deltas ADD COLUMN explored BLOB;
ALTER TABLE alignments ADD COLUMN conflicts INTEGER NOT NULL DEFAULT 0;
