//! Throw curves: the shape in which a throw is drawn against its reference,
//! shared by REST (`repoint-twin` computes them from the store) and the Rerun
//! view (`repoint-view` logs them). Against cam angle every quantity is a bin
//! mean over [0, π].

use repoint_api::BearerNumber;
use serde::Serialize;
use utoipa::ToSchema;

use crate::ThrowRecord;

/// Cam-angle bins over [0, π]: 2° each.
pub const CAM_BINS: usize = 90;

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Series {
    pub quantity: String,
    pub values: Vec<Option<f64>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct AngleQuantity {
    pub quantity: String,
    /// This throw's mean in each bin (null: no sample there).
    pub value: Vec<Option<f64>>,
    /// The reference: mean and band, per bin (absent without reference throws).
    pub reference: Option<Vec<Option<f64>>>,
    pub reference_lo: Option<Vec<Option<f64>>>,
    pub reference_hi: Option<Vec<Option<f64>>>,
    /// This throw minus the reference, per bin.
    pub deviation: Option<Vec<Option<f64>>>,
    /// Bins where this throw lies outside the band.
    pub bins_outside_band: usize,
    /// The compared throw's mean in each bin, if one was asked for.
    pub compare: Option<Vec<Option<f64>>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct BearerCurves {
    #[schema(value_type = u8)]
    pub bearer: BearerNumber,
    /// Time from the throw's start, s, at full rate (the recording's margins included).
    pub time_s: Vec<f64>,
    pub by_time: Vec<Series>,
    /// Bin centres, rad.
    pub cam_angle_rad: Vec<f64>,
    pub by_cam_angle: Vec<AngleQuantity>,
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ThrowCurves {
    pub throw: ThrowRecord,
    /// The throws the reference is drawn from (same direction, learnt into the
    /// baseline in force at this throw).
    pub reference_throws: Vec<i64>,
    /// Why there is no reference, when there is none.
    pub reference_missing: Option<String>,
    pub compare: Option<ThrowRecord>,
    pub bearers: Vec<BearerCurves>,
}
