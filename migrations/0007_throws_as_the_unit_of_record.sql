-- The throw as the unit of record. A switch is idle well over 99 % of the day:
-- each throw is kept whole at full rate (one compressed column block per throw,
-- bearer and channel), and every bearer has a summary per interval (mean, min,
-- max of every channel), throws included. Raw rows (`telemetry`) become an
-- optional ring of the last minutes. Summaries are kept row by row while recent
-- and compacted into blocks (one per switch, bearer and hour) after that.

ALTER TABLE throws ADD COLUMN recorded_from_ns INTEGER;    -- the recording's window: NULL if none was kept
ALTER TABLE throws ADD COLUMN recorded_to_ns INTEGER;
ALTER TABLE throws ADD COLUMN reference INTEGER NOT NULL DEFAULT 0;  -- 1: learnt into the baseline
ALTER TABLE throws ADD COLUMN truncated INTEGER NOT NULL DEFAULT 0;  -- 1: longer than the recording cap

-- `stream` is `t_ns`, `seq` or a channel's name; `data` is a column block
-- (services/twin/src/blocks.rs) of `samples` values `width` bytes wide.
CREATE TABLE throw_channels (
    throw_id INTEGER NOT NULL REFERENCES throws (id) ON DELETE CASCADE,
    bearer   INTEGER NOT NULL,
    stream   TEXT NOT NULL,
    samples  INTEGER NOT NULL,
    width    INTEGER NOT NULL,
    data     BLOB NOT NULL,
    PRIMARY KEY (throw_id, bearer, stream)
) WITHOUT ROWID;

-- Recent summaries, one row per switch, bearer and interval. NULL: no sample of
-- the interval had the channel (the model's, on late samples), or, for rows
-- moved from the earlier one-second means, not kept then.
CREATE TABLE summaries (
    switch_id   INTEGER NOT NULL REFERENCES switch_ids (id),
    bearer      INTEGER NOT NULL,
    t_ns        INTEGER NOT NULL,             -- start of the interval
    interval_ns INTEGER NOT NULL,
    samples     INTEGER NOT NULL,
    terminal_voltage_v_mean REAL,
    terminal_voltage_v_min REAL,
    terminal_voltage_v_max REAL,
    current_a_mean REAL,
    current_a_min REAL,
    current_a_max REAL,
    motor_speed_rad_s_mean REAL,
    motor_speed_rad_s_min REAL,
    motor_speed_rad_s_max REAL,
    motor_angle_rad_mean REAL,
    motor_angle_rad_min REAL,
    motor_angle_rad_max REAL,
    cam_angle_rad_mean REAL,
    cam_angle_rad_min REAL,
    cam_angle_rad_max REAL,
    motor_temperature_c_mean REAL,
    motor_temperature_c_min REAL,
    motor_temperature_c_max REAL,
    gearhead_temperature_c_mean REAL,
    gearhead_temperature_c_min REAL,
    gearhead_temperature_c_max REAL,
    supply_voltage_v_mean REAL,
    supply_voltage_v_min REAL,
    supply_voltage_v_max REAL,
    drive_status_mean REAL,
    drive_status_min REAL,
    drive_status_max REAL,
    model_current_a_mean REAL,
    model_current_a_min REAL,
    model_current_a_max REAL,
    model_motor_speed_rad_s_mean REAL,
    model_motor_speed_rad_s_min REAL,
    model_motor_speed_rad_s_max REAL,
    model_cam_angle_rad_mean REAL,
    model_cam_angle_rad_min REAL,
    model_cam_angle_rad_max REAL,
    model_cam_torque_nm_mean REAL,
    model_cam_torque_nm_min REAL,
    model_cam_torque_nm_max REAL,
    max_abs_current_a REAL,
    PRIMARY KEY (switch_id, bearer, t_ns)
) WITHOUT ROWID;

-- Older summaries: one block per switch, bearer and hour, each column of the
-- rows above a column block (NaN for NULL), in the same order.
CREATE TABLE summary_blocks (
    switch_id INTEGER NOT NULL REFERENCES switch_ids (id),
    bearer    INTEGER NOT NULL,
    hour_ns   INTEGER NOT NULL,               -- start of the hour
    rows      INTEGER NOT NULL,
    first_ns  INTEGER NOT NULL,
    end_ns    INTEGER NOT NULL,               -- end of its last interval
    data      BLOB NOT NULL,
    PRIMARY KEY (switch_id, bearer, hour_ns)
) WITHOUT ROWID;

-- The earlier one-second means become summaries; what they kept is kept.
INSERT INTO summaries SELECT m.switch_id, m.bearer, m.t_ns, 1000000000, m.samples,
    m.terminal_voltage_v, NULL, NULL, m.current_a, NULL, NULL, m.motor_speed_rad_s, NULL, NULL, NULL, NULL, NULL, m.cam_angle_rad, NULL, NULL, m.motor_temperature_c, NULL, NULL, m.gearhead_temperature_c, NULL, NULL, m.supply_voltage_v, NULL, NULL, NULL, NULL, NULL, m.model_current_a, NULL, NULL, NULL, NULL, NULL, NULL, NULL, NULL, m.model_cam_torque_nm, NULL, NULL, m.max_abs_current_a
    FROM telemetry_1s m;
DROP TABLE telemetry_1s;

-- Raw rows of the earlier layout are set aside: retention turns them into
-- throw recordings (those within a throw's window) and summaries, then drops
-- the table. `telemetry` starts again as the optional raw ring.
ALTER TABLE telemetry RENAME TO legacy_telemetry;
CREATE TABLE telemetry (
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
