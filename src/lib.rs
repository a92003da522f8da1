//! gridnav: GRU-DDQN path planners for mobile robots on 2-D grid maps.
//!
//! Layout follows DESIGN.md section 1: `map` (grids, MovingAI files, area types,
//! reward and discount fields), `plan` (exact A*, Dijkstra), `gpu` (device selection,
//! kernel registry), `render` (path PNGs).
pub mod agent;
pub mod env;
pub mod gpu;
pub mod hash;
pub mod map;
pub mod nn;
pub mod plan;
pub mod render;
