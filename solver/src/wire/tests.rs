//! The wire format's tests: round trips, limits, hostile bytes and the
//! specification's own examples.

#[cfg(target_arch = "wasm32")]
use wasm_bindgen_test::wasm_bindgen_test as test;

use nalgebra::Isometry3;

use super::*;
use crate::camera::{Interior, WorldFromCamera};
use crate::synth::{SynthConfig, SyntheticScene};

fn small_scene() -> SyntheticScene {
    SyntheticScene::new(SynthConfig {
        width_px: 64,
        height_px: 48,
        ..SynthConfig::default()
    })
}

fn server_messages() -> Vec<ServerMessage> {
    let mut scene = small_scene();
    let images = scene.render_frame(2);
    vec![
        ServerMessage::StreamInfo(StreamInfo {
            source: "synthetic ✓".into(),
            frame_rate_hz: 25.0,
            started_unix_us: 1_765_000_000_000_000,
            cameras: scene.cameras().to_vec(),
        }),
        ServerMessage::FrameSet(FrameSet {
            sequence: 2,
            capture_time_us: 80_000,
            images: images
                .into_iter()
                .enumerate()
                .map(|(i, image)| CameraImage {
                    camera_index: i as u8,
                    image,
                })
                .collect(),
        }),
        ServerMessage::Error {
            code: ErrorCode::UnknownKind,
            message: "no".into(),
        },
        ServerMessage::Error {
            code: ErrorCode::Other(77),
            message: String::new(),
        },
        ServerMessage::Pong { nonce: u64::MAX },
        ServerMessage::RecordingStatus {
            recording: true,
            frame_sets_written: 1234,
            frame_sets_lost: 0,
            directory: "/tmp/recordings/rec-1".into(),
        },
        ServerMessage::Error {
            code: ErrorCode::Forbidden,
            message: "viewers may not record".into(),
        },
        ServerMessage::PreviewSet(PreviewSet {
            sequence: 9,
            capture_time_us: 360_000,
            images: vec![PreviewImage {
                camera_index: 1,
                downscale: 2,
                width_px: 32,
                height_px: 24,
                jpeg: vec![0xff, 0xd8, 0xff, 0xd9],
            }],
        }),
        ServerMessage::TargetSet(TargetSet {
            sequence: 9,
            capture_time_us: 360_000,
            cameras: vec![
                CameraTargets {
                    camera_index: 0,
                    targets: vec![WireTarget {
                        x_px: 12.25,
                        y_px: 40.125,
                        pixel_count: 31,
                    }],
                },
                CameraTargets {
                    camera_index: 2,
                    targets: vec![],
                },
            ],
        }),
        ServerMessage::RecordingList(vec![RecordingSummary {
            name: "rec-1765000000".into(),
            frame_sets: 250,
            duration_s: 9.96,
            frame_rate_hz: 25.0,
            camera_count: 3,
        }]),
        ServerMessage::RecordingList(vec![]),
        ServerMessage::PlaybackStatus {
            name: "rec-1".into(),
            position: 17,
            frame_sets: 250,
            playing: false,
        },
    ]
}

#[test]
fn server_messages_round_trip() {
    for message in server_messages() {
        let bytes = message.encode().expect("encodable");
        let decoded = ServerMessage::decode(&bytes).expect("decodable");
        match (&message, &decoded) {
            (ServerMessage::StreamInfo(a), ServerMessage::StreamInfo(b)) => {
                assert_eq!(a.source, b.source);
                for (ca, cb) in a.cameras.iter().zip(&b.cameras) {
                    assert_eq!(ca.name, cb.name);
                    let error = ca.world_from_camera.0.inverse() * cb.world_from_camera.0;
                    assert!(error.translation.vector.norm() < 1e-12);
                    assert!(error.rotation.angle() < 1e-12);
                }
            }
            _ => assert_eq!(message, decoded),
        }
    }
}

#[test]
fn a_frame_set_encodes_alone_as_in_its_message() {
    for message in server_messages() {
        if let ServerMessage::FrameSet(set) = &message {
            assert_eq!(set.encode(), message.encode());
        }
    }
}

#[test]
fn a_frame_sets_header_is_read_without_its_images() {
    for message in server_messages() {
        let bytes = message.encode().expect("encodable");
        let peeked = ServerMessage::peek_frame_set(&bytes).expect("peeks");
        match message {
            ServerMessage::FrameSet(set) => {
                assert_eq!(peeked, Some((set.sequence, set.capture_time_us)));
            }
            _ => assert_eq!(peeked, None),
        }
    }
    assert!(ServerMessage::peek_frame_set(&[1, 2, 3]).is_err());
}

#[test]
fn client_messages_round_trip() {
    for message in [
        ClientMessage::subscribe_all(12.5),
        ClientMessage::Subscribe {
            max_frame_rate_hz: 0.0,
            images: ImageDelivery::Preview {
                downscale: 4,
                jpeg_quality: 70,
            },
            targets: true,
        },
        ClientMessage::Subscribe {
            max_frame_rate_hz: 5.0,
            images: ImageDelivery::None,
            targets: true,
        },
        ClientMessage::Ping { nonce: 7 },
        ClientMessage::StartRecording,
        ClientMessage::StopRecording,
        ClientMessage::ListRecordings,
        ClientMessage::OpenRecording {
            name: "rec-1765000000".into(),
        },
        ClientMessage::Playback(PlaybackCommand::Play),
        ClientMessage::Playback(PlaybackCommand::Pause),
        ClientMessage::Playback(PlaybackCommand::Step(-3)),
        ClientMessage::Playback(PlaybackCommand::Seek(120)),
        ClientMessage::WatchLive,
        ClientMessage::ChangeSource { recording: None },
        ClientMessage::ChangeSource {
            recording: Some("rec-2".into()),
        },
    ] {
        assert_eq!(ClientMessage::decode(&message.encode()), Ok(message));
    }
}

#[test]
fn bad_subscriptions_and_playback_commands_are_named() {
    let preview = |downscale, jpeg_quality| {
        ClientMessage::Subscribe {
            max_frame_rate_hz: 0.0,
            images: ImageDelivery::Preview {
                downscale,
                jpeg_quality,
            },
            targets: false,
        }
        .encode()
    };
    for (bytes, field) in [
        (preview(0, 80), "downscale"),
        (preview(MAX_PREVIEW_DOWNSCALE + 1, 80), "downscale"),
        (preview(2, 0), "jpeg_quality"),
        (preview(2, 101), "jpeg_quality"),
    ] {
        assert!(
            matches!(ClientMessage::decode(&bytes), Err(WireError::Invalid { field: f, .. }) if f == field),
            "{field}"
        );
    }
    let mut bytes = ClientMessage::subscribe_all(0.0).encode();
    bytes[12] = 3;
    assert!(matches!(
        ClientMessage::decode(&bytes),
        Err(WireError::Invalid {
            field: "images",
            ..
        })
    ));
    let mut bytes = ClientMessage::Playback(PlaybackCommand::Seek(1)).encode();
    bytes[9..17].copy_from_slice(&(-1_i64).to_le_bytes());
    assert!(matches!(
        ClientMessage::decode(&bytes),
        Err(WireError::Invalid { field: "value", .. })
    ));
    bytes[8] = 9;
    assert!(matches!(
        ClientMessage::decode(&bytes),
        Err(WireError::Invalid {
            field: "command",
            ..
        })
    ));
}

#[test]
fn a_target_count_the_message_cannot_hold_is_refused_before_allocating() {
    let mut bytes = ServerMessage::TargetSet(TargetSet {
        sequence: 0,
        capture_time_us: 0,
        cameras: vec![CameraTargets {
            camera_index: 0,
            targets: vec![],
        }],
    })
    .encode()
    .expect("encodable");
    let count_at = bytes.len() - 4;
    bytes[count_at..].copy_from_slice(&60_000_u32.to_le_bytes());
    assert!(matches!(
        ServerMessage::decode(&bytes),
        Err(WireError::Truncated {
            field: "targets",
            ..
        })
    ));
}

#[test]
fn every_truncation_is_an_error_not_a_panic() {
    for message in server_messages() {
        let bytes = message.encode().expect("encodable");
        for length in 0..bytes.len() {
            assert!(
                ServerMessage::decode(&bytes[..length]).is_err(),
                "prefix {length}"
            );
        }
    }
    let ping = ClientMessage::Ping { nonce: 1 }.encode();
    for length in 0..ping.len() {
        assert!(matches!(
            ClientMessage::decode(&ping[..length]),
            Err(WireError::Truncated { .. })
        ));
    }
}

#[test]
fn header_problems_are_named() {
    let mut bytes = ClientMessage::Ping { nonce: 1 }.encode();
    bytes[0] = b'X';
    assert!(matches!(
        ClientMessage::decode(&bytes),
        Err(WireError::BadMagic { .. })
    ));

    let mut bytes = ClientMessage::Ping { nonce: 1 }.encode();
    bytes[4..6].copy_from_slice(&9_u16.to_le_bytes());
    let error = ClientMessage::decode(&bytes).expect_err("version 9");
    assert_eq!(error, WireError::UnsupportedVersion { found: 9 });
    assert_eq!(error.code(), ErrorCode::UnsupportedVersion);

    let mut bytes = ClientMessage::Ping { nonce: 1 }.encode();
    bytes[6..8].copy_from_slice(&0x0fff_u16.to_le_bytes());
    assert_eq!(
        ClientMessage::decode(&bytes),
        Err(WireError::UnknownKind { kind: 0x0fff })
    );

    // Server kinds are unknown to the server's decoder and vice versa.
    let pong = ServerMessage::Pong { nonce: 3 }
        .encode()
        .expect("encodable");
    assert!(matches!(
        ClientMessage::decode(&pong),
        Err(WireError::UnknownKind { .. })
    ));

    let mut bytes = ClientMessage::Ping { nonce: 1 }.encode();
    bytes.push(0);
    assert_eq!(
        ClientMessage::decode(&bytes),
        Err(WireError::TrailingBytes { extra: 1 })
    );
}

#[test]
fn invalid_values_are_rejected() {
    let mut bytes = ClientMessage::subscribe_all(1.0).encode();
    bytes[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(matches!(
        ClientMessage::decode(&bytes),
        Err(WireError::Invalid { .. })
    ));

    let too_long = ServerMessage::StreamInfo(StreamInfo {
        source: "x".repeat(MAX_STRING_BYTES + 1),
        frame_rate_hz: 25.0,
        started_unix_us: 1_765_000_000_000_000,
        cameras: small_scene().cameras().to_vec(),
    });
    assert!(matches!(
        too_long.encode(),
        Err(WireError::Invalid {
            field: "source",
            ..
        })
    ));

    let no_cameras = ServerMessage::StreamInfo(StreamInfo {
        source: String::new(),
        frame_rate_hz: 25.0,
        started_unix_us: 1_765_000_000_000_000,
        cameras: vec![],
    });
    assert!(no_cameras.encode().is_err());
}

#[test]
fn long_error_messages_are_cut_on_a_character_boundary() {
    let message = ServerMessage::Error {
        code: ErrorCode::Malformed,
        message: "é".repeat(600),
    };
    let bytes = message.encode().expect("encodable");
    let ServerMessage::Error { message, .. } = ServerMessage::decode(&bytes).expect("ok") else {
        panic!("decoded another kind");
    };
    assert_eq!(message.len(), MAX_STRING_BYTES);
}

#[test]
fn a_default_triplet_has_the_documented_size() {
    let mut scene = SyntheticScene::new(SynthConfig::default());
    let images = scene.render_frame(0);
    let frame_set = ServerMessage::FrameSet(FrameSet {
        sequence: 0,
        capture_time_us: 0,
        images: images
            .into_iter()
            .enumerate()
            .map(|(i, image)| CameraImage {
                camera_index: i as u8,
                image,
            })
            .collect(),
    });
    let bytes = frame_set.encode().expect("encodable");
    assert_eq!(bytes.len(), HEADER_BYTES + 8 + 8 + 1 + 3 * (6 + 768 * 576));
}

/// The messages the specification's examples show, by the name each
/// example gives.
#[allow(
    clippy::too_many_lines,
    reason = "one value per message kind, as the spec lists them"
)]
fn spec_messages() -> Vec<(&'static str, Vec<u8>)> {
    let camera = Camera {
        name: "c0".into(),
        width_px: 4,
        height_px: 2,
        interior: Interior::pinhole(800.0, nalgebra::Point2::new(2.0, 1.0)),
        world_from_camera: WorldFromCamera(Isometry3::identity()),
    };
    let image =
        GrayImage::from_pixels(2, 2, vec![0, 64, 128, 255]).unwrap_or_else(|e| panic!("{e}"));
    let server = [
        (
            "StreamInfo",
            ServerMessage::StreamInfo(StreamInfo {
                source: "synthetic".into(),
                frame_rate_hz: 25.0,
                started_unix_us: 1_765_000_000_000_000,
                cameras: vec![camera],
            }),
        ),
        (
            "FrameSet",
            ServerMessage::FrameSet(FrameSet {
                sequence: 2,
                capture_time_us: 80_000,
                images: vec![CameraImage {
                    camera_index: 0,
                    image,
                }],
            }),
        ),
        (
            "Error",
            ServerMessage::Error {
                code: ErrorCode::UnknownKind,
                message: "no".into(),
            },
        ),
        ("Pong", ServerMessage::Pong { nonce: 1 }),
        (
            "RecordingStatus",
            ServerMessage::RecordingStatus {
                recording: true,
                frame_sets_written: 12,
                frame_sets_lost: 0,
                directory: "rec-1".into(),
            },
        ),
        (
            "PreviewSet",
            ServerMessage::PreviewSet(PreviewSet {
                sequence: 9,
                capture_time_us: 360_000,
                images: vec![PreviewImage {
                    camera_index: 1,
                    downscale: 2,
                    width_px: 2,
                    height_px: 1,
                    jpeg: vec![0xff, 0xd8, 0xff, 0xd9],
                }],
            }),
        ),
        (
            "TargetSet",
            ServerMessage::TargetSet(TargetSet {
                sequence: 9,
                capture_time_us: 360_000,
                cameras: vec![CameraTargets {
                    camera_index: 0,
                    targets: vec![WireTarget {
                        x_px: 10.5,
                        y_px: 20.25,
                        pixel_count: 7,
                    }],
                }],
            }),
        ),
        (
            "RecordingList",
            ServerMessage::RecordingList(vec![RecordingSummary {
                name: "rec-1".into(),
                frame_sets: 90,
                duration_s: 3.6,
                frame_rate_hz: 25.0,
                camera_count: 3,
            }]),
        ),
        (
            "PlaybackStatus",
            ServerMessage::PlaybackStatus {
                name: "rec-1".into(),
                position: 4,
                frame_sets: 90,
                playing: true,
            },
        ),
    ];
    let client = [
        (
            "Subscribe",
            ClientMessage::Subscribe {
                max_frame_rate_hz: 0.0,
                images: ImageDelivery::Preview {
                    downscale: 4,
                    jpeg_quality: 70,
                },
                targets: true,
            },
        ),
        ("Ping", ClientMessage::Ping { nonce: 7 }),
        ("StartRecording", ClientMessage::StartRecording),
        ("StopRecording", ClientMessage::StopRecording),
        ("ListRecordings", ClientMessage::ListRecordings),
        (
            "OpenRecording",
            ClientMessage::OpenRecording {
                name: "rec-1".into(),
            },
        ),
        (
            "Playback",
            ClientMessage::Playback(PlaybackCommand::Step(-2)),
        ),
        ("WatchLive", ClientMessage::WatchLive),
        (
            "ChangeSource",
            ClientMessage::ChangeSource {
                recording: Some("rec-1".into()),
            },
        ),
    ];
    let mut all: Vec<(&'static str, Vec<u8>)> = server
        .into_iter()
        .map(|(name, message)| {
            let bytes = message.encode().unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(
                ServerMessage::decode(&bytes).as_ref(),
                Ok(&message),
                "{name}"
            );
            (name, bytes)
        })
        .collect();
    all.extend(client.into_iter().map(|(name, message)| {
        let bytes = message.encode();
        assert_eq!(
            ClientMessage::decode(&bytes).as_ref(),
            Ok(&message),
            "{name}"
        );
        (name, bytes)
    }));
    all
}

/// The examples of the specification (`spec.md`): per "Example `NAME`",
/// the bytes of the hex block that follows it.
fn spec_examples() -> Vec<(String, Vec<u8>)> {
    let mut examples: Vec<(String, Vec<u8>)> = Vec::new();
    let mut in_block = false;
    for line in include_str!("spec.md").lines() {
        let doc = line.trim();
        if let Some(rest) = doc.strip_prefix("Example `") {
            let name = rest.split('`').next().unwrap_or_default();
            examples.push((name.to_owned(), Vec::new()));
        } else if doc.starts_with("```") {
            in_block = !in_block && !examples.is_empty();
        } else if in_block && let Some((_, bytes)) = examples.last_mut() {
            for hex in doc.split_whitespace() {
                bytes.push(u8::from_str_radix(hex, 16).unwrap_or_else(|e| panic!("{hex}: {e}")));
            }
        }
    }
    examples
}

#[test]
fn the_specs_examples_are_the_codecs_bytes() {
    let messages = spec_messages();
    let examples = spec_examples();
    if std::env::var_os("BODYCAP_PRINT_WIRE_EXAMPLES").is_some() {
        for (name, bytes) in &messages {
            println!("{name}");
            for row in bytes.chunks(16) {
                let hex: Vec<String> = row.iter().map(|b| format!("{b:02x}")).collect();
                println!("{}", hex.join(" "));
            }
        }
    }
    assert_eq!(
        examples.len(),
        messages.len(),
        "one example per message kind"
    );
    for ((name, bytes), (example_name, example)) in messages.iter().zip(&examples) {
        assert_eq!(name, example_name, "examples in the order of the kinds");
        assert_eq!(
            bytes, example,
            "{name}: the spec's bytes differ from the codec's"
        );
    }
    // Every kind has its example.
    let kinds: std::collections::BTreeSet<u16> = messages
        .iter()
        .map(|(_, bytes)| u16::from_le_bytes([bytes[6], bytes[7]]))
        .collect();
    assert_eq!(kinds.len(), messages.len());
}
