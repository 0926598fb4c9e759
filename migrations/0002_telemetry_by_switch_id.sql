-- Telemetry keyed by a small integer per switch and by time, in one B-tree.
-- The first schema keyed it by (site, switch, bearer, seq) text with a second
-- index on time: two B-trees with repeated text keys held inserts to ~90k rows/s
-- on the reference machine, under the 150k bearer-samples/s a site needs. Keying
-- by time keeps the duplicate check (a replayed sample has the same time).

CREATE TABLE switch_ids (
    id     INTEGER PRIMARY KEY,
    site   TEXT NOT NULL,
    switch TEXT NOT NULL,
    UNIQUE (site, switch)
);
INSERT INTO switch_ids (site, switch) SELECT site, switch FROM switches ORDER BY site, switch;

CREATE TABLE telemetry_v2 (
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
    model_current_a         REAL NOT NULL,
    model_motor_speed_rad_s REAL NOT NULL,
    model_cam_angle_rad     REAL NOT NULL,
    model_cam_torque_nm     REAL NOT NULL,
    PRIMARY KEY (switch_id, bearer, t_ns)
) WITHOUT ROWID;
INSERT OR IGNORE INTO telemetry_v2
    SELECT i.id, t.bearer, t.t_ns, t.seq, t.terminal_voltage_v, t.current_a, t.motor_speed_rad_s, t.motor_angle_rad,
           t.cam_angle_rad, t.motor_temperature_c, t.gearhead_temperature_c, t.supply_voltage_v, t.drive_status,
           t.model_current_a, t.model_motor_speed_rad_s, t.model_cam_angle_rad, t.model_cam_torque_nm
    FROM telemetry t JOIN switch_ids i ON i.site = t.site AND i.switch = t.switch;
DROP TABLE telemetry;
ALTER TABLE telemetry_v2 RENAME TO telemetry;

CREATE TABLE telemetry_1s_v2 (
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
    model_current_a         REAL NOT NULL,
    model_cam_torque_nm     REAL NOT NULL,
    PRIMARY KEY (switch_id, bearer, t_ns)
) WITHOUT ROWID;
INSERT INTO telemetry_1s_v2
    SELECT i.id, m.bearer, m.t_ns, m.samples, m.terminal_voltage_v, m.current_a, m.max_abs_current_a,
           m.motor_speed_rad_s, m.cam_angle_rad, m.motor_temperature_c, m.gearhead_temperature_c,
           m.supply_voltage_v, m.model_current_a, m.model_cam_torque_nm
    FROM telemetry_1s m JOIN switch_ids i ON i.site = m.site AND i.switch = m.switch;
DROP TABLE telemetry_1s;
ALTER TABLE telemetry_1s_v2 RENAME TO telemetry_1s;
