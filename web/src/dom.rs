//! Small helpers on the page's DOM that every panel uses; a leaf, so that
//! the panels need not import the app for them.

use wasm_bindgen::{JsCast, JsValue};
use web_sys::Document;

/// The page's element `id` as a `T`, or what is wrong.
pub(crate) fn element<T: JsCast>(document: &Document, id: &str) -> Result<T, JsValue> {
    document
        .get_element_by_id(id)
        .ok_or_else(|| JsValue::from_str(&format!("the page has no element #{id}")))?
        .dyn_into::<T>()
        .map_err(|_| JsValue::from_str(&format!("#{id} is not the expected kind of element")))
}

/// A JS error's text.
pub(crate) fn js_error(value: &JsValue) -> String {
    value.as_string().unwrap_or_else(|| format!("{value:?}"))
}
