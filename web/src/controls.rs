//! The recording and playback controls: the bridge's recordings, watched
//! privately or replayed to every viewer, the page's playback (play, pause,
//! step, seek), recording, and the notice line. A leaf: the buttons send
//! their messages through a callback of the app's.

use std::rc::Rc;

use solver::wire::{ClientMessage, PlaybackCommand, RecordingSummary};
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use web_sys::{Document, HtmlElement, HtmlInputElement};

use crate::dom::element;

/// The recording and playback controls of the page.
pub(crate) struct Controls {
    recordings: HtmlElement,
    playback: HtmlElement,
    seek: HtmlInputElement,
    label: HtmlElement,
    notice: HtmlElement,
}

impl Controls {
    /// The page's controls.
    pub(crate) fn find(document: &Document) -> Result<Self, JsValue> {
        Ok(Self {
            recordings: element(document, "recordings")?,
            playback: element(document, "playback")?,
            seek: element(document, "seek")?,
            label: element(document, "playback-label")?,
            notice: element(document, "notice")?,
        })
    }

    /// Shows `text` in the notice line.
    pub(crate) fn notice(&self, text: &str) {
        self.notice.set_text_content(Some(text));
    }

    /// One entry per recording: watch it here, or replay it to everyone.
    pub(crate) fn show_recordings(
        &self,
        document: &Document,
        recordings: &[RecordingSummary],
    ) -> Result<(), JsValue> {
        while let Some(child) = self.recordings.first_child() {
            self.recordings.remove_child(&child)?;
        }
        if recordings.is_empty() {
            self.notice("no recordings on the bridge yet");
        }
        for recording in recordings {
            let item = document.create_element("li")?;
            let label = document.create_element("span")?;
            label.set_text_content(Some(&format!(
                "{} · {} sets · {:.1} s",
                recording.name, recording.frame_sets, recording.duration_s
            )));
            item.append_child(&label)?;
            for (action, text) in [("watch", "Watch"), ("replay", "Replay to all")] {
                let button = document.create_element("button")?;
                button.set_attribute("type", "button")?;
                button.set_attribute("data-action", action)?;
                button.set_attribute("data-name", &recording.name)?;
                button.set_text_content(Some(text));
                item.append_child(&button)?;
            }
            self.recordings.append_child(&item)?;
        }
        Ok(())
    }

    /// Shows the page's playback of recording `name`.
    pub(crate) fn show_playback(&self, name: &str, position: u64, frame_sets: u64, playing: bool) {
        self.playback.set_hidden(false);
        self.seek.set_max(&frame_sets.saturating_sub(1).to_string());
        self.seek.set_value(&position.to_string());
        let state = if playing { "playing" } else { "paused" };
        self.label.set_text_content(Some(&format!(
            "{name}: set {position} of {frame_sets} · {state}"
        )));
    }

    /// Hides the playback controls.
    pub(crate) fn hide_playback(&self) {
        self.playback.set_hidden(true);
    }
}

/// Wires the controls' buttons to the messages they send to the bridge
/// through `send`.
pub(crate) fn install(
    controls: &Controls,
    document: &Document,
    send: &Rc<dyn Fn(&ClientMessage)>,
) -> Result<(), JsValue> {
    let buttons: [(&str, ClientMessage); 8] = [
        ("record-start", ClientMessage::StartRecording),
        ("record-stop", ClientMessage::StopRecording),
        (
            "own-source",
            ClientMessage::ChangeSource { recording: None },
        ),
        ("list-recordings", ClientMessage::ListRecordings),
        ("play", ClientMessage::Playback(PlaybackCommand::Play)),
        ("pause", ClientMessage::Playback(PlaybackCommand::Pause)),
        (
            "step-back",
            ClientMessage::Playback(PlaybackCommand::Step(-1)),
        ),
        (
            "step-forward",
            ClientMessage::Playback(PlaybackCommand::Step(1)),
        ),
    ];
    let listen = |id: &str, event: &str, handler: Box<dyn FnMut(web_sys::Event)>| {
        let target: HtmlElement = element(document, id)?;
        let closure = Closure::<dyn FnMut(web_sys::Event)>::new(handler);
        target.add_event_listener_with_callback(event, closure.as_ref().unchecked_ref())?;
        // The listeners live as long as the page.
        closure.forget();
        Ok::<(), JsValue>(())
    };
    for (id, message) in buttons {
        let send = Rc::clone(send);
        listen(id, "click", Box::new(move |_| send(&message)))?;
    }
    let live = Rc::clone(send);
    listen(
        "live",
        "click",
        Box::new(move |_| live(&ClientMessage::WatchLive)),
    )?;
    let (seek, to) = (controls.seek.clone(), Rc::clone(send));
    listen(
        "seek",
        "change",
        Box::new(move |_| {
            if let Ok(index) = seek.value().parse::<u64>() {
                to(&ClientMessage::Playback(PlaybackCommand::Seek(index)));
            }
        }),
    )?;
    // The recordings' buttons come and go: one listener on their list.
    let send = Rc::clone(send);
    listen(
        "recordings",
        "click",
        Box::new(move |event: web_sys::Event| {
            let Some(button) = event
                .target()
                .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
                .and_then(|e| e.closest("button").ok().flatten())
            else {
                return;
            };
            let (Some(action), Some(name)) = (
                button.get_attribute("data-action"),
                button.get_attribute("data-name"),
            ) else {
                return;
            };
            let message = if action == "replay" {
                ClientMessage::ChangeSource {
                    recording: Some(name),
                }
            } else {
                ClientMessage::OpenRecording { name }
            };
            send(&message);
        }),
    )?;
    Ok(())
}
