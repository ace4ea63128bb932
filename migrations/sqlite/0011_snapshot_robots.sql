-- Each robot's facts beside its graph (request bytes, codec, nodes per
-- tier) as they stood at the snapshot, as the service writes them (JSON),
-- so that a start from a snapshot does not total them over every stored
-- delta. NULL for snapshots made before: those are totalled as before.
ALTER TABLE snapshots ADD COLUMN robots TEXT;
