//! File formats that the command line, the bridge and the page share, each
//! defined once with its documentation: the writer and the reader of a
//! format live side by side, so that what one side writes the other reads.
//!
//! | module | file |
//! |---|---|
//! | [`points`] | `points.json`: the 3-D points of every frame set, with their precision and targets (`bodycap reconstruct`, the page) |
//! | [`trajectories`] | `trajectories.json`: anonymous 3-D trajectories (`bodycap reconstruct`, the page; read by `bodycap fit`) |
//!
//! Formats of other tools live with their subject: [`crate::trc`],
//! [`crate::c3d`], [`crate::bvh`], [`crate::rig_formats`],
//! [`crate::wand_files`].

pub mod points;
pub mod trajectories;
