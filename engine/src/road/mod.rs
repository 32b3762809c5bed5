//! Roads with geometry: the road network a run drives on, in f64. A road is a reference line
//! of OpenDRIVE's planView pieces (`geometry`) with lanes across it whose widths are cubics
//! in s (`lanes`), so lanes open and end; roads join end to end and through junctions, and
//! the lane graph follows the joins (`network`); a world point is placed on a road by its
//! Frenet coordinates (`frenet`). An OpenDRIVE file is read into this by `crate::opendrive`;
//! the common highway shapes (curves, on-ramps, exits, lane drops) are built into it by
//! `highway`.
//!
//! The model is docs/model.md, "The road"; the formulas and what each is tested against are in
//! docs/roads.md. Nothing here knows of vehicles: `world` and `perception` use it.

pub mod frenet;
pub mod geometry;
pub mod highway;
pub mod lanes;
pub mod network;

pub use geometry::{Piece, Pose, ReferenceLine, Shape};
pub use lanes::{Cubic, Lane, Lanes, Section};
pub use network::{Contact, Junction, LaneRef, Link, Location, Network, Road};
