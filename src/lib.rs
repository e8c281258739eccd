//! # granpack
//!
//! Initial configurations of 2D granular beds: polydisperse disks settled
//! under gravity in a container closed at the bottom and sides, with the
//! overlap of every contact. Stage 1 ([`front`]) packs the disks with a
//! gravity-aware advancing front; stage 2 ([`equilibrium`]) moves them to the
//! static equilibrium of elastic contacts, friction and gravity.
#![warn(missing_docs)]
#![deny(rustdoc::broken_intra_doc_links)]

pub mod balance;
pub mod bed;
pub mod container;
pub mod ensemble;
pub mod equilibrium;
pub mod error;
pub mod front;
pub mod grid;
pub mod io;
pub mod metrics;
pub mod multistart;
pub mod paper;
pub mod pipeline;
pub mod sizes;
pub mod units;
pub mod verify;

pub use bed::{Bed, Contact, Disk, Material, Model, Support, WallContact};
pub use container::{Container, Wall};
pub use error::{Error, Result};
