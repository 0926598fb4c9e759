-- A checkpoint a twin could not resume from (its switch's file changed under it,
-- or a newer version wrote it), moved here before the fresh twin's first
-- checkpoint takes its place, so what it had learnt is never overwritten and
-- can be recovered by hand (or by a version that reads it).
CREATE TABLE checkpoints_refused (
    site       TEXT NOT NULL,
    switch     TEXT NOT NULL,
    refused_ns INTEGER NOT NULL,   -- wall clock when it was refused
    t_ns       INTEGER NOT NULL,   -- its twin's last sample, as stored
    reason     TEXT NOT NULL,
    json       TEXT NOT NULL,
    PRIMARY KEY (site, switch, refused_ns)
) WITHOUT ROWID;
