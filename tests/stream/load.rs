//! Many clients at once: slow readers, garbage senders and a viewer on a
//! slow link.

use std::time::Duration;

use anyhow::bail;
use bodycap_tests::bridge::{ScratchWebDir, start};
use futures_util::SinkExt as _;
use solver::wire::{ClientMessage, ErrorCode, ImageDelivery, ServerMessage};
use tokio_tungstenite::tungstenite::Message;

use crate::{connect, expect_error, frame_sets, next_message, ping};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
pub(super) async fn eight_clients_two_slow_and_one_sending_garbage() -> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-eight")?;
    let server = start(web.path(), 25.0).await?;
    let addr = server.local_addr;
    // Two clients that read one message a second, and one that sends
    // garbage before it reads.
    let mut slow = Vec::new();
    for _ in 0..2 {
        slow.push(connect(addr).await?);
    }
    let mut rude = connect(addr).await?;
    rude.send(Message::Binary(vec![0xde, 0xad, 0xbe, 0xef].into()))
        .await?;
    let slow_readers = tokio::spawn(async move {
        for _ in 0..3 {
            for socket in &mut slow {
                let _ = next_message(socket, false).await;
            }
            tokio::time::sleep(Duration::from_secs(1)).await;
        }
        slow
    });
    // Five fast readers each count 40 sets and the span they came from.
    let mut fast = Vec::new();
    for _ in 0..5 {
        fast.push(tokio::spawn(async move {
            let mut socket = connect(addr).await?;
            frame_sets(&mut socket, 40).await
        }));
    }
    // Each fast reader gets its 40 sets in order while the slow ones lag;
    // how many it may lose when the machine is busy is the queue's bound,
    // not a rate, and is not asserted.
    for reader in fast {
        reader.await??;
    }
    expect_error(&mut rude, ErrorCode::Malformed).await?;
    ping(&mut rude, 9).await?;
    let _slow = slow_readers.await?;
    server.shutdown().await?;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
pub(super) async fn a_viewer_on_a_slow_link_gets_previews_and_the_bridges_targets()
-> anyhow::Result<()> {
    let web = ScratchWebDir::new("stream-preview")?;
    let server = start(web.path(), 25.0).await?;
    let mut full = connect(server.local_addr).await?;
    let mut slow_link = connect(server.local_addr).await?;
    let preview = ClientMessage::Subscribe {
        max_frame_rate_hz: 0.0,
        images: ImageDelivery::Preview {
            downscale: 4,
            jpeg_quality: 70,
        },
        targets: true,
    };
    slow_link
        .send(Message::Binary(preview.encode().into()))
        .await?;
    ping(&mut slow_link, 1).await?;
    // Six sets as the slow link sees them: targets, then the preview.
    let mut seen = Vec::new();
    while seen.len() < 6 {
        match next_message(&mut slow_link, false).await? {
            ServerMessage::TargetSet(targets) => {
                let ServerMessage::PreviewSet(preview) =
                    next_message(&mut slow_link, false).await?
                else {
                    bail!("a TargetSet not followed by its PreviewSet");
                };
                assert_eq!(preview.sequence, targets.sequence);
                seen.push((targets, preview));
            }
            ServerMessage::FrameSet(_) => bail!("full images for a preview subscriber"),
            _ => {}
        }
    }
    // The full-image client's sets of the same numbers.
    let mut full_sets = std::collections::HashMap::new();
    let last = seen.last().map_or(0, |(t, _)| t.sequence);
    while full_sets.len() < 200 {
        if let ServerMessage::FrameSet(set) = next_message(&mut full, false).await? {
            let sequence = set.sequence;
            full_sets.insert(sequence, set);
            if sequence >= last {
                break;
            }
        }
    }
    let mut compared = 0;
    for (targets, preview) in &seen {
        let raw_bytes: usize = 3 * 768 * 576;
        let preview_bytes: usize = preview.images.iter().map(|i| i.jpeg.len()).sum();
        assert!(
            preview_bytes * 30 < raw_bytes,
            "preview {preview_bytes} bytes vs {raw_bytes} raw"
        );
        for image in &preview.images {
            assert_eq!(
                (image.width_px, image.height_px, image.downscale),
                (192, 144, 4)
            );
            assert_eq!(&image.jpeg[..2], &[0xff, 0xd8], "a JPEG stream");
        }
        // The targets are the detector's on the full images.
        let Some(set) = full_sets.get(&targets.sequence) else {
            continue;
        };
        for (camera, image) in targets.cameras.iter().zip(&set.images) {
            let native =
                solver::detect::detect(&image.image, &solver::detect::DetectConfig::default());
            assert!(!native.is_empty());
            assert_eq!(camera.targets.len(), native.len());
            for (sent, detected) in camera.targets.iter().zip(&native) {
                assert_eq!(
                    (sent.x_px, sent.y_px),
                    (detected.position_px.x, detected.position_px.y)
                );
            }
        }
        compared += 1;
    }
    assert!(compared >= 3, "only {compared} sets seen by both clients");
    // Targets only, no images.
    let targets_only = ClientMessage::Subscribe {
        max_frame_rate_hz: 0.0,
        images: ImageDelivery::None,
        targets: true,
    };
    slow_link
        .send(Message::Binary(targets_only.encode().into()))
        .await?;
    ping(&mut slow_link, 2).await?;
    for _ in 0..3 {
        assert!(matches!(
            next_message(&mut slow_link, false).await?,
            ServerMessage::TargetSet(_)
        ));
    }
    server.shutdown().await?;
    Ok(())
}
