//! The container: a box closed at the bottom (`y = 0`) and the sides
//! (`x = 0`, `x = width`), open at the top.

use serde::{Deserialize, Serialize};

/// A rectangular container open at the top.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Container {
    /// Inner width `W` in metres (> 0).
    pub width: f64,
}

/// One of the three walls of the container.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Wall {
    /// `x = 0`.
    Left,
    /// `x = width`.
    Right,
    /// `y = 0`.
    Bottom,
}

impl Wall {
    /// All walls, in a fixed order.
    pub const ALL: [Wall; 3] = [Wall::Left, Wall::Right, Wall::Bottom];

    /// Name used in bed files.
    pub fn name(self) -> &'static str {
        match self {
            Wall::Left => "left",
            Wall::Right => "right",
            Wall::Bottom => "bottom",
        }
    }
}

impl Container {
    /// Unit normal pointing from a disk into `wall`.
    pub fn wall_normal(wall: Wall) -> [f64; 2] {
        match wall {
            Wall::Left => [-1.0, 0.0],
            Wall::Right => [1.0, 0.0],
            Wall::Bottom => [0.0, -1.0],
        }
    }

    /// Overlap `r - distance(centre, wall)` of a disk with a wall (negative: gap).
    pub fn wall_overlap(&self, wall: Wall, x: f64, y: f64, r: f64) -> f64 {
        match wall {
            Wall::Left => r - x,
            Wall::Right => r - (self.width - x),
            Wall::Bottom => r - y,
        }
    }
}
