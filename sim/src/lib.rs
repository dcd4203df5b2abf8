//! Synthetic walks: a robot walks a path through procedurally textured ground, scene
//! after scene, and the renderer writes an `imost-walk/1` folder whose ground truth is
//! exact (it is rendered from the same true pose as the image).
//!
//! This is the seed of the simulator: ground materials by region, a legged gait, test
//! frames from a second, offset pass. Real photographic textures, obstacles and
//! vegetation come later.

pub mod material;
pub mod render;
pub mod scene;

pub use scene::{SceneSpec, WalkSpec, demo_walk, render_walk};
