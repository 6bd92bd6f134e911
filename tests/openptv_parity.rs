//! Parity with OpenPTV on real images: `tests/data/openptv_cavity` holds the
//! images of OpenPTV's `test_cavity` experiment and the `_targets` files that
//! the OpenPTV C library (optv 0.3.2) wrote for them. In its OpenPTV mode our
//! detector must find every one of those targets — same pixel count, extents
//! and grey sum, position within 0.01 px — and no other.

use std::path::{Path, PathBuf};

use bridge::image_io::read_gray8;
use solver::detect::{
    OPENPTV_HIGHPASS_HALF_WIDTH_PX, OpenPtvTargetParams, detect_openptv, openptv_highpass,
    read_openptv_targets, write_openptv_targets,
};

const TOLERANCE_PX: f64 = 0.01;

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/openptv_cavity")
}

#[test]
fn every_openptv_target_and_no_other() -> anyhow::Result<()> {
    let targ_rec = std::fs::read_to_string(data().join("parameters/targ_rec.par"))?;
    let mut identical_files = 0;
    let mut total = 0;
    let mut worst_px: f64 = 0.0;
    for camera in 0..4 {
        let params = OpenPtvTargetParams::from_targ_rec_par(&targ_rec, 4, camera)?;
        for frame in ["10001", "10002"] {
            let name = format!("cam{}.{frame}", camera + 1);
            let image = read_gray8(&data().join("img").join(&name))?;
            let expected_text =
                std::fs::read_to_string(data().join(format!("optv_targets/{name}_targets")))?;
            let expected = read_openptv_targets(&expected_text)?;
            let highpass = openptv_highpass(&image, OPENPTV_HIGHPASS_HALF_WIDTH_PX);
            let found = detect_openptv(&highpass, &params);
            assert_eq!(found.len(), expected.len(), "{name}: target count");
            for (index, (ours, theirs)) in found.iter().zip(&expected).enumerate() {
                let offset = (ours.position_px - theirs.position_px).norm();
                worst_px = worst_px.max(offset);
                assert!(
                    offset <= TOLERANCE_PX
                        && (
                            ours.pixel_count,
                            ours.extent_x_px,
                            ours.extent_y_px,
                            ours.sum_grey
                        ) == (
                            theirs.pixel_count,
                            theirs.extent_x_px,
                            theirs.extent_y_px,
                            theirs.sum_grey
                        ),
                    "{name}, target {index}: ours {ours:?}, OpenPTV's {theirs:?}"
                );
            }
            total += found.len();
            identical_files += usize::from(write_openptv_targets(&found) == expected_text);
        }
    }
    println!(
        "OpenPTV parity: {total} targets in 8 images, worst offset {worst_px:.6} px, \
         {identical_files} of 8 files byte-identical"
    );
    assert_eq!(
        identical_files, 8,
        "the written _targets files differ from OpenPTV's"
    );
    Ok(())
}
