//! The workflow panel's download links: blobs made of what the worker sent,
//! one link per file, an older one replaced and its object URL revoked.

use wasm_bindgen::JsValue;
use web_sys::{Document, HtmlElement};

/// The list of download links and the object URLs they hold.
pub(super) struct Downloads {
    document: Document,
    list: HtmlElement,
    object_urls: Vec<String>,
}

impl Downloads {
    /// The links go into `list`.
    pub(super) fn new(document: &Document, list: HtmlElement) -> Self {
        Self {
            document: document.clone(),
            list,
            object_urls: Vec::new(),
        }
    }

    /// A download link `id` for `text` as `file_name`, replacing an older
    /// one.
    pub(super) fn add_text(&mut self, id: &str, file_name: &str, mime: &str, text: &str) {
        self.add_blob(
            id,
            file_name,
            mime,
            &js_sys::Array::of1(&JsValue::from_str(text)),
        );
    }

    /// A download link `id` for the blob of `parts` (strings or byte
    /// arrays) as `file_name`, replacing an older one.
    pub(super) fn add_blob(
        &mut self,
        id: &str,
        file_name: &str,
        mime: &str,
        parts: &js_sys::Array,
    ) {
        let made = (|| {
            let options = web_sys::BlobPropertyBag::new();
            options.set_type(mime);
            let blob = web_sys::Blob::new_with_u8_array_sequence_and_options(parts, &options)?;
            let url = web_sys::Url::create_object_url_with_blob(&blob)?;
            if let Some(old) = self.document.get_element_by_id(id) {
                if let Some(href) = old.get_attribute("href") {
                    let _ = web_sys::Url::revoke_object_url(&href);
                    self.object_urls.retain(|u| *u != href);
                }
                old.remove();
            }
            let link = self.document.create_element("a")?;
            link.set_id(id);
            link.set_attribute("href", &url)?;
            link.set_attribute("download", file_name)?;
            link.set_text_content(Some(file_name));
            let item = self.document.create_element("li")?;
            item.append_child(&link)?;
            self.list.append_child(&item)?;
            self.object_urls.push(url);
            Ok::<(), JsValue>(())
        })();
        if let Err(error) = made {
            web_sys::console::warn_1(&error);
        }
    }
}

impl Drop for Downloads {
    fn drop(&mut self) {
        for url in &self.object_urls {
            let _ = web_sys::Url::revoke_object_url(url);
        }
    }
}
