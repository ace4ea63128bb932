-- The writer's lease: of the instances on one database, only the one that
-- holds the lease applies and stores deltas. It is taken when free or
-- expired (the generation goes up by one each time), renewed well before it
-- expires, and given up at a clean stop. Every batch of deltas is stored
-- only if its transaction still reads the generation its writer took
-- (fencing): a writer that lost its lease (paused, cut off) cannot store
-- another delta, even before it notices.
CREATE TABLE writer_lease (
    map        TEXT COLLATE "C" PRIMARY KEY,
    generation BIGINT NOT NULL,
    -- The instance holding it: its id and the REST address it serves on.
    holder     TEXT NOT NULL,
    expires_at TIMESTAMPTZ NOT NULL
);
