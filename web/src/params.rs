//! The page's URL parameters (see the crate documentation): which bridge,
//! which graphics, what the bridge should send, where the images are
//! painted, how fine the skin is. A leaf.

use solver::wire::{ClientMessage, ImageDelivery};

use crate::dom::js_error;
use crate::scene::BackendChoice;

/// What the page's URL asks for.
pub(crate) struct PageParams {
    /// The bridge's WebSocket URL (`?bridge=`, else the page's own host).
    pub bridge_url: String,
    /// Whether the page named its bridge.
    pub explicit_bridge: bool,
    /// `?standalone=1`: no bridge.
    pub standalone: bool,
    /// `?backend=`.
    pub backend: BackendChoice,
    /// The subscription the parameters ask for, if any.
    pub subscription: Option<ClientMessage>,
    /// `?paint=page`: the camera images painted in the page.
    pub paint_in_page: bool,
    /// `?skin=0|1|2`: the skin's Catmull–Clark levels.
    pub skin_levels: Option<u8>,
}

impl PageParams {
    /// The parameters of the page at `location`.
    pub(crate) fn of(location: &web_sys::Location) -> Result<Self, String> {
        let params =
            web_sys::UrlSearchParams::new_with_str(&location.search().map_err(|e| js_error(&e))?)
                .map_err(|e| js_error(&e))?;
        let default_url = default_bridge_url(location, &params)?;
        Ok(Self {
            explicit_bridge: params.get("bridge").is_some(),
            standalone: params
                .get("standalone")
                .is_some_and(|v| v == "1" || v == "true"),
            bridge_url: params.get("bridge").unwrap_or(default_url),
            backend: match params.get("backend").as_deref() {
                Some("webgl2" | "webgl" | "gl") => BackendChoice::WebGl2,
                Some("webgpu") => BackendChoice::WebGpu,
                _ => BackendChoice::Auto,
            },
            subscription: subscription_from(&params),
            paint_in_page: params.get("paint").as_deref() == Some("page"),
            skin_levels: params.get("skin").and_then(|text| text.parse::<u8>().ok()),
        })
    }
}

/// The bridge of the page's own host, with the page's `token` if any.
fn default_bridge_url(
    location: &web_sys::Location,
    params: &web_sys::UrlSearchParams,
) -> Result<String, String> {
    let scheme = if location.protocol().map_err(|e| js_error(&e))? == "https:" {
        "wss"
    } else {
        "ws"
    };
    // A bridge beyond loopback wants the token of the page's URL.
    let token = params
        .get("token")
        .map(|t| format!("?token={}", String::from(js_sys::encode_uri_component(&t))))
        .unwrap_or_default();
    Ok(format!(
        "{scheme}://{}/ws{token}",
        location.host().map_err(|e| js_error(&e))?
    ))
}

/// The subscription the page's parameters ask for (`fps`, `preview`,
/// `quality`, `targets`), or none for the bridge's default (every full set).
fn subscription_from(params: &web_sys::UrlSearchParams) -> Option<ClientMessage> {
    let rate = params.get("fps").and_then(|text| text.parse::<f32>().ok());
    let downscale = params
        .get("preview")
        .and_then(|text| text.parse::<u8>().ok());
    let targets = params
        .get("targets")
        .is_some_and(|t| t == "1" || t == "true");
    if rate.is_none() && downscale.is_none() && !targets {
        return None;
    }
    let images = match downscale {
        Some(downscale) => ImageDelivery::Preview {
            downscale: downscale.clamp(1, solver::wire::MAX_PREVIEW_DOWNSCALE),
            jpeg_quality: params
                .get("quality")
                .and_then(|text| text.parse::<u8>().ok())
                .unwrap_or(70)
                .clamp(1, 100),
        },
        None => ImageDelivery::Full,
    };
    Some(ClientMessage::Subscribe {
        max_frame_rate_hz: rate.unwrap_or(0.0).max(0.0),
        images,
        targets,
    })
}
