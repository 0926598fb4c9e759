-- repoint-twin schema. Times are UTC ns since the Unix epoch.

CREATE TABLE switches (
    site              TEXT NOT NULL,
    switch            TEXT NOT NULL,
    preset            TEXT,
    params_json       TEXT NOT NULL,          -- SwitchParams, as registered
    registered_ns     INTEGER NOT NULL,
    decommissioned_ns INTEGER,                -- NULL while in service
    PRIMARY KEY (site, switch)
);

-- Raw telemetry with the twin's model beside it, kept for the retention window.
CREATE TABLE telemetry (
    site        TEXT NOT NULL,
    switch      TEXT NOT NULL,
    bearer      INTEGER NOT NULL,
    seq         INTEGER NOT NULL,
    t_ns        INTEGER NOT NULL,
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
    PRIMARY KEY (site, switch, bearer, seq)
) WITHOUT ROWID;
CREATE INDEX telemetry_by_time ON telemetry (site, switch, bearer, t_ns);

-- One-second means of telemetry older than the raw window, kept much longer.
CREATE TABLE telemetry_1s (
    site        TEXT NOT NULL,
    switch      TEXT NOT NULL,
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
    PRIMARY KEY (site, switch, bearer, t_ns)
) WITHOUT ROWID;

CREATE TABLE throws (
    id                  INTEGER PRIMARY KEY,
    site                TEXT NOT NULL,
    switch              TEXT NOT NULL,
    started_ns          INTEGER NOT NULL,
    ended_ns            INTEGER NOT NULL,
    direction           TEXT NOT NULL,        -- normal_to_reverse | reverse_to_normal
    duration_s          REAL NOT NULL,
    locked              INTEGER NOT NULL,     -- 1 if it ended locked at the far end
    peak_current_a      REAL NOT NULL,
    electrical_energy_j REAL NOT NULL,
    bearers_json        TEXT NOT NULL         -- per bearer: peak current, energy, peak model cam torque
);
CREATE INDEX throws_by_switch ON throws (site, switch, started_ns);

CREATE TABLE health_snapshots (
    site   TEXT NOT NULL,
    switch TEXT NOT NULL,
    t_ns   INTEGER NOT NULL,
    json   TEXT NOT NULL,
    PRIMARY KEY (site, switch, t_ns)
) WITHOUT ROWID;

CREATE TABLE alarms (
    id              INTEGER PRIMARY KEY,
    site            TEXT NOT NULL,
    switch          TEXT NOT NULL,
    bearer          INTEGER,
    severity        TEXT NOT NULL,            -- degraded | fault
    cause           TEXT NOT NULL,
    raised_ns       INTEGER NOT NULL,
    acknowledged_ns INTEGER,
    cleared_ns      INTEGER
);

-- The latest twin state per switch, so a restarted service resumes each twin.
CREATE TABLE checkpoints (
    site   TEXT NOT NULL,
    switch TEXT NOT NULL,
    t_ns   INTEGER NOT NULL,
    json   TEXT NOT NULL,
    PRIMARY KEY (site, switch)
) WITHOUT ROWID;
