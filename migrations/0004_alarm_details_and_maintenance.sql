-- Alarms carry their message and evidence; maintenance is recorded (it restarts
-- each switch's baseline learning).
ALTER TABLE alarms ADD COLUMN message TEXT NOT NULL DEFAULT '';
ALTER TABLE alarms ADD COLUMN evidence_json TEXT;
CREATE INDEX alarms_open ON alarms (site, switch, cleared_ns);

CREATE TABLE maintenance (
    id     INTEGER PRIMARY KEY,
    site   TEXT NOT NULL,
    switch TEXT NOT NULL,
    t_ns   INTEGER NOT NULL,
    note   TEXT NOT NULL
);
