//! The timeline of a fitted motion: play, pause and scrub it, and switch
//! what of the body is drawn. A leaf: its controls report a
//! [`TimelineEvent`] to a callback of the app's.

use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{Document, HtmlElement, HtmlInputElement};

use crate::dom::element;
use crate::motion_view::{Layers, MotionView};
use crate::scene::{Scene, Segment};
use crate::skin_view::{MeshVertex, SkinView};

/// What the timeline's controls did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum TimelineEvent {
    /// The play button was pressed.
    Play,
    /// The scrubber moved.
    Scrub,
    /// A layer switch changed.
    Switch,
}

/// The timeline of a fitted motion: play and scrub.
pub(crate) struct Timeline {
    panel: HtmlElement,
    play: HtmlElement,
    scrub: HtmlInputElement,
    label: HtmlElement,
    motion: Option<MotionView>,
    /// The frame shown.
    frame: usize,
    /// What of the body is drawn, from the switches.
    layers: Layers,
    /// The switches: skeleton, ellipsoids, skin.
    switches: [HtmlInputElement; 3],
    /// The posed skin of the frame shown (reused).
    skin_vertices: Vec<MeshVertex>,
    /// Vertices of the shown frame's skin that the contact and the
    /// untangling moved.
    skin_pressed: usize,
    playing: bool,
    /// Animation time of the frame shown, milliseconds.
    shown_at_ms: Option<f64>,
}

impl Timeline {
    /// The page's timeline.
    pub(crate) fn find(document: &Document) -> Result<Self, JsValue> {
        Ok(Self {
            panel: element(document, "timeline")?,
            play: element(document, "timeline-play")?,
            scrub: element(document, "timeline-scrub")?,
            label: element(document, "timeline-label")?,
            motion: None,
            frame: 0,
            layers: Layers::default(),
            switches: [
                element(document, "layer-skeleton")?,
                element(document, "layer-ellipsoids")?,
                element(document, "layer-skin")?,
            ],
            skin_vertices: Vec::new(),
            skin_pressed: 0,
            playing: false,
            shown_at_ms: None,
        })
    }

    /// Shows `motion` from its first frame, playing.
    pub(crate) fn load(&mut self, motion: MotionView) {
        self.scrub
            .set_max(&motion.frame_count().saturating_sub(1).to_string());
        self.motion = Some(motion);
        self.frame = 0;
        self.playing = true;
        self.shown_at_ms = None;
        self.panel.set_hidden(false);
    }

    /// Moves on at the motion's frame rate while playing (looping); whether
    /// the frame changed.
    pub(crate) fn advance(&mut self, now_ms: f64) -> bool {
        let Some(motion) = &self.motion else {
            return false;
        };
        if !self.playing {
            self.shown_at_ms = None;
            return false;
        }
        let shown_at = *self.shown_at_ms.get_or_insert(now_ms);
        let frame_ms = (motion.frame_time_s * 1e3).max(1.0);
        let steps = ((now_ms - shown_at) / frame_ms) as usize;
        if steps == 0 {
            return false;
        }
        self.shown_at_ms = Some(shown_at + steps as f64 * frame_ms);
        self.frame = (self.frame + steps) % motion.frame_count().max(1);
        true
    }

    /// Gives the motion its skin (built with the fit, or refined since).
    pub(crate) fn set_skin(&mut self, skin: SkinView) {
        if let Some(motion) = &mut self.motion {
            motion.skin = Some(skin);
        }
    }

    /// Reads the switches.
    pub(crate) fn read_switches(&mut self) {
        let [skeleton, ellipsoids, skin] = &self.switches;
        self.layers = Layers {
            skeleton: skeleton.checked(),
            ellipsoids: ellipsoids.checked(),
            skin: skin.checked(),
        };
    }

    /// The frame shown.
    pub(crate) fn frame(&self) -> usize {
        self.frame
    }

    /// Vertices of the shown frame's skin that the contact and the
    /// untangling moved.
    pub(crate) fn skin_pressed(&self) -> usize {
        self.skin_pressed
    }

    /// Frames of the motion's skin with an untangling.
    pub(crate) fn untangled_frames(&self) -> usize {
        self.motion
            .as_ref()
            .and_then(|m| m.skin.as_ref())
            .map_or(0, SkinView::untangled_frames)
    }

    /// Plays or pauses; the frame paused on.
    pub(crate) fn toggle_play(&mut self) -> Option<usize> {
        self.playing = !self.playing;
        self.show();
        (!self.playing && self.motion.is_some()).then_some(self.frame)
    }

    /// Pauses on the scrubber's frame; that frame, if the scrubber reads.
    pub(crate) fn scrubbed(&mut self) -> Option<usize> {
        let frame = self.scrub.value().parse::<usize>().ok()?;
        self.playing = false;
        self.frame = frame;
        Some(frame)
    }

    /// Puts the frame shown of the motion into the 3-D view `scene` (with
    /// `cloud` over it), and the frame into the controls.
    pub(crate) fn draw(&mut self, scene: Option<&mut Scene>, cloud: &[Segment]) {
        if let (Some(scene), Some(motion)) = (scene, &self.motion) {
            let (frame, layers) = (self.frame, self.layers);
            let mut segments = motion.segments(frame, layers);
            segments.extend_from_slice(cloud);
            scene.set_overlay(&segments);
            match (&motion.skin, layers.skin) {
                (Some(skin), true) => {
                    self.skin_pressed = skin.pose(frame, &mut self.skin_vertices);
                    scene.set_skin_vertices(Some(&self.skin_vertices));
                }
                _ => scene.set_skin_vertices(None),
            }
        }
        self.show();
    }

    fn show(&self) {
        let Some(motion) = &self.motion else { return };
        self.scrub.set_value(&self.frame.to_string());
        self.play
            .set_text_content(Some(if self.playing { "Pause" } else { "Play" }));
        self.label.set_text_content(Some(&format!(
            "frame {} of {} · {:.2} s",
            self.frame,
            motion.frame_count(),
            self.frame as f64 * motion.frame_time_s
        )));
    }
}

impl Timeline {
    /// Wires the play button, the scrubber and the switches to `on_event`.
    pub(crate) fn install(
        &self,
        on_event: impl Fn(TimelineEvent) + Clone + 'static,
    ) -> Result<(), JsValue> {
        let listen = |target: &HtmlElement, name: &str, event: TimelineEvent| {
            let on_event = on_event.clone();
            let listener = Closure::<dyn FnMut()>::new(move || on_event(event));
            target.add_event_listener_with_callback(name, listener.as_ref().unchecked_ref())?;
            // The listeners live as long as the page.
            listener.forget();
            Ok::<(), JsValue>(())
        };
        listen(&self.play, "click", TimelineEvent::Play)?;
        listen(&self.scrub, "input", TimelineEvent::Scrub)?;
        for switch in &self.switches {
            listen(switch, "change", TimelineEvent::Switch)?;
        }
        Ok(())
    }
}
