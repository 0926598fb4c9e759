-- Samples that arrive after their instant was stepped are stored without the
-- model's values (the model never saw them): the model columns may be NULL.
-- SQLite cannot drop NOT NULL in place, so the table is rebuilt, keeping its key.
CREATE TABLE telemetry_v3 (
    switch_id   INTEGER NOT NULL REFERENCES switch_ids (id),
    bearer      INTEGER NOT NULL,
    t_ns        INTEGER NOT NULL,
    seq         INTEGER NOT NULL,
    terminal_voltage_v      REAL NOT NULL,
    current_a               REAL NOT NULL,
    motor_speed_rad_s       REAL NOT NULL,
    motor_angle_rad         REAL NOT NULL,
    cam_angle_rad           REAL NOT NULL,
    motor_temperature_c     REAL NOT NULL,
    gearhead_temperature_c  REAL NOT NULL,
    supply_voltage_v        REAL NOT NULL,
    drive_status            INTEGER NOT NULL,
    model_current_a         REAL,
    model_motor_speed_rad_s REAL,
    model_cam_angle_rad     REAL,
    model_cam_torque_nm     REAL,
    PRIMARY KEY (switch_id, bearer, t_ns)
) WITHOUT ROWID;
INSERT INTO telemetry_v3 SELECT * FROM telemetry;
DROP TABLE telemetry;
ALTER TABLE telemetry_v3 RENAME TO telemetry;

-- How each throw ended: locked, not_locked, reversed, did_not_move, incomplete.
ALTER TABLE throws ADD COLUMN outcome TEXT;
UPDATE throws SET outcome = CASE WHEN locked THEN 'locked' ELSE 'not_locked' END;
