-- A second of a bearer whose samples all came late (stored, never stepped) has
-- no model values: its one-second means keep the model columns NULL, where
-- before retention failed on that second for good.
CREATE TABLE telemetry_1s_v3 (
    switch_id   INTEGER NOT NULL REFERENCES switch_ids (id),
    bearer      INTEGER NOT NULL,
    t_ns        INTEGER NOT NULL,             -- start of the second
    samples     INTEGER NOT NULL,
    terminal_voltage_v      REAL NOT NULL,
    current_a               REAL NOT NULL,
    max_abs_current_a       REAL NOT NULL,
    motor_speed_rad_s       REAL NOT NULL,
    cam_angle_rad           REAL NOT NULL,
    motor_temperature_c     REAL NOT NULL,
    gearhead_temperature_c  REAL NOT NULL,
    supply_voltage_v        REAL NOT NULL,
    model_current_a         REAL,
    model_cam_torque_nm     REAL,
    PRIMARY KEY (switch_id, bearer, t_ns)
) WITHOUT ROWID;
INSERT INTO telemetry_1s_v3 SELECT * FROM telemetry_1s;
DROP TABLE telemetry_1s;
ALTER TABLE telemetry_1s_v3 RENAME TO telemetry_1s;
