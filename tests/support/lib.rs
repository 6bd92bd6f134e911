//! Helpers shared by bodycap's cross-crate and browser tests.
//!
//! | module | what it gives a test |
//! |---|---|
//! | [`bridge`] | a bridge serving on a free loopback port, in process |
//! | [`chrome`] | chromedriver and a headless Chromium session, with its console |
//! | [`pixels`] | screenshot analysis: bright blobs, colours, blankness |
//! | [`static_site`] | a directory served as plain static files (no bridge) |
//! | [`truth`] | an exported BVH against the synthetic walker's joint angles |

pub mod bridge;
pub mod chrome;
pub mod pixels;
pub mod static_site;
pub mod truth;
