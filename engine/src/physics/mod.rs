//! The physics a decision goes through before it moves a vehicle, and the test of what came of
//! it: `control` turns a decision into steering and acceleration (the quintic lane-change
//! reference and the PD loops of eq. 3-5), `dynamics` integrates the single-track model
//! (eq. 1, 2), and `collision` measures every pair (I_col, eq. 6-8) and counts crashes.

pub mod collision;
pub mod control;
pub mod dynamics;
