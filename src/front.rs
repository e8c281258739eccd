//! Stage 1: the gravity advancing front (Feng, Han & Owen 2003, with the
//! support and repose rules of the paper's Fig. 3).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which pocket of the front is filled next.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Order {
    /// Lowest pocket first (priority queue keyed by the landing height of a reference radius).
    #[default]
    Lowest,
    /// The paper's "in turn": pockets left to right, restarting at the left wall after the right.
    Sweep,
}

/// How the drawn sizes are ordered for placement (size-coherent structures).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Arrange {
    /// In the order drawn.
    #[default]
    Random,
    /// Sorted coarse to fine: the bed fines upward.
    GradedUp,
    /// Sorted fine to coarse: the bed coarsens upward.
    GradedDown,
    /// The order of a radius-list file.
    File,
}

/// Stage-1 settings. Lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PackingSettings {
    /// Number of disks (default 1000 unless `height` is set).
    pub n: Option<usize>,
    /// Container width; default a roughly square bed for `n` disks.
    pub width: Option<f64>,
    /// Stop once no disk fits below this height (m).
    pub height: Option<f64>,
    /// Pocket order.
    pub order: Order,
    /// Repose angle in degrees, in [0, 90]; 90 turns the repose rule off.
    pub repose_deg: f64,
    /// Size arrangement.
    pub arrange: Arrange,
}

impl Default for PackingSettings {
    fn default() -> Self {
        PackingSettings {
            n: None,
            width: None,
            height: None,
            order: Order::Lowest,
            repose_deg: 30.0,
            arrange: Arrange::Random,
        }
    }
}

/// Default number of disks: the paper's Table 1 bed.
pub const DEFAULT_N: usize = 1000;

impl PackingSettings {
    /// Checks ranges that do not depend on the sizes.
    pub fn validate(&self) -> Result<()> {
        if self.n == Some(0) {
            return Err(Error::setting("--n", "must be >= 1"));
        }
        if let Some(w) = self.width {
            crate::bed::positive("--width", w)?;
        }
        if let Some(h) = self.height {
            crate::bed::positive("--height", h)?;
        }
        if !(self.repose_deg.is_finite() && (0.0..=90.0).contains(&self.repose_deg)) {
            return Err(Error::setting(
                "--repose",
                format!("must lie in [0, 90] degrees, got {}", self.repose_deg),
            ));
        }
        Ok(())
    }
}
