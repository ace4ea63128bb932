-- Access tokens. Only a token's SHA-256 is kept: the token itself is shown
-- once, when it is made. `id` is its public handle (list, revoke); a robot
-- token names the one robot it may upload for.

CREATE TABLE tokens (
    id TEXT PRIMARY KEY,
    hash TEXT NOT NULL UNIQUE,
    role TEXT NOT NULL CHECK (role IN ('robot', 'operator', 'admin')),
    robot TEXT,
    label TEXT NOT NULL DEFAULT '',
    created_at TEXT NOT NULL,
    revoked_at TEXT,
    CHECK ((role = 'robot') = (robot IS NOT NULL))
);
