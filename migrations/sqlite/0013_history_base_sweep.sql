-- A compaction writes its new base first (from then on the history before
-- it cannot be replayed, so a start must know), then deletes rows in many
-- small transactions. `sweeping_from` is the base before it while those
-- deletions go on, NULL once they are all done: a compaction that stopped
-- half-way (a crash, a shutdown) is finished by the next one from there.
ALTER TABLE history_base ADD COLUMN sweeping_from INTEGER;
