-- What the switch itself reported about each throw, from its events.
ALTER TABLE throws ADD COLUMN detected_locked INTEGER;   -- 1/0 from its detection, NULL if it did not report
ALTER TABLE throws ADD COLUMN commanded_ns INTEGER;      -- its throw_commanded event
ALTER TABLE throws ADD COLUMN request_id TEXT;
