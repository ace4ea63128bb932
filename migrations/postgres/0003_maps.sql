-- Many maps per deployment. The maps besides `default` (each in a schema of
-- its own, `map_<name>`, of the same database, with the same tables) are
-- listed here, in the default map's schema, with the merge thresholds they
-- were made with (JSON, `MergeConfig`): a map's deltas are replayed under
-- the thresholds they were merged with. In a map's own schema this table
-- stays empty.
CREATE TABLE maps (
    name       TEXT COLLATE "C" PRIMARY KEY,
    thresholds TEXT NOT NULL,
    created_at TEXT COLLATE "C" NOT NULL
);

-- The maps a token may act on, comma-separated (map names hold no comma);
-- '': every map. Tokens live in the default map's schema.
ALTER TABLE tokens ADD COLUMN maps TEXT NOT NULL DEFAULT '';
