-- Many maps per deployment. The maps besides `default` (each in a database
-- of its own: `<db stem>.maps/<map>.db` beside the default's file) are
-- listed here, in the default map's database, with the merge thresholds
-- they were made with (JSON, `MergeConfig`): a map's deltas are replayed
-- under the thresholds they were merged with. In a map's own database this
-- table stays empty.
CREATE TABLE maps (
    name       TEXT PRIMARY KEY,
    thresholds TEXT NOT NULL,
    created_at TEXT NOT NULL
);

-- The maps a token may act on, comma-separated (map names hold no comma);
-- '': every map. Tokens live in the default map's database.
ALTER TABLE tokens ADD COLUMN maps TEXT NOT NULL DEFAULT '';
