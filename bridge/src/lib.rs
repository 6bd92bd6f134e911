//! # bridge — from cameras to browsers
//!
//! The native half of bodycap. It owns everything the solver may not do: it
//! talks to devices, keeps time, spawns threads and opens sockets. It only
//! orchestrates: every computation on the data is a `solver` call.
//!
//! | module | what it does |
//! |---|---|
//! | [`access`] | tokens, roles and the Origin check of the stream |
//! | [`commands`] | the offline commands (`bodycap detect`, …) |
//! | [`cameras`] | V4L2 cameras: device listing, GREY/YUYV/MJPG to grey |
//! | [`calib_files`] | calibration files by extension: bodycap JSON, Anipose / Pose2Sim TOML, OpenCV-style JSON |
//! | [`image_io`] | 8-bit grey TIFF, PNG and PGM files |
//! | [`recorder`] | recording the live stream, lossless and crash-safe |
//! | [`recording`] | the capture directory format (images + an append-only index) |
//! | [`source`] | frame-set sources (the synthetic capture) publishing encoded [`solver::wire`] messages |
//! | [`products`] | what is made once per set for every client that asks: JPEG previews, detected targets |
//! | [`triplets`] | frames of free-running cameras grouped into sets by time |
//! | [`server`] | HTTP for the web app and the WebSocket stream, one bounded queue per client |

pub mod access;
pub mod calib_files;
pub mod cameras;
pub mod commands;
pub mod image_io;
pub mod products;
pub mod recorder;
pub mod recording;
pub mod server;
pub mod source;
pub mod triplets;
pub mod video;

pub use server::{RunningServer, ServeConfig, serve};
pub use source::{SourceKind, SourceStats};
