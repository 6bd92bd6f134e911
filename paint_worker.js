// The camera views' image layer, painted off the page's main thread (see
// web/src/camera_views.rs). The page transfers each view's image canvas here
// once ({kind: 'canvas', camera, canvas}), then, at most once per animation
// frame, the views' new images together ({kind: 'paint', items}), each item
// grey pixels ({kind: 'grey', camera, width, height, pixels}, one byte per
// pixel), a decoded preview ({kind: 'bitmap', camera, bitmap}, drawn at the
// canvas's size) or nothing ({kind: 'clear', camera}). The batch is painted
// at once, so the compositor takes its canvases in one frame, and answered
// with {kind: 'painted'}: the page sends the next batch only then, so the
// newest images win and none queue up here.
'use strict';

const views = [];

onmessage = ({ data }) => {
  if (data.kind === 'canvas') {
    views[data.camera] = {
      canvas: data.canvas,
      context: data.canvas.getContext('2d', { alpha: false }),
      image: null,
      words: null,
    };
    return;
  }
  if (data.kind !== 'paint') {
    console.warn(`bodycap paint worker: unknown message kind ${data.kind}`);
    return;
  }
  for (const item of data.items) {
    paint(item);
  }
  postMessage({ kind: 'painted' });
};

function paint(item) {
  const view = views[item.camera];
  if (!view) {
    console.warn(`bodycap paint worker: no canvas for camera ${item.camera}`);
    return;
  }
  switch (item.kind) {
    case 'grey':
      paintGrey(view, item.width, item.height, new Uint8Array(item.pixels));
      break;
    case 'bitmap':
      view.context.drawImage(item.bitmap, 0, 0, view.canvas.width, view.canvas.height);
      item.bitmap.close();
      break;
    case 'clear':
      view.context.fillStyle = '#000';
      view.context.fillRect(0, 0, view.canvas.width, view.canvas.height);
      break;
    default:
      console.warn(`bodycap paint worker: unknown item kind ${item.kind}`);
  }
}

// Grey to opaque RGBA, one 32-bit word per pixel (little-endian: A B G R).
function paintGrey(view, width, height, grey) {
  if (view.canvas.width !== width || view.canvas.height !== height) {
    view.canvas.width = width;
    view.canvas.height = height;
  }
  if (!view.image || view.image.width !== width || view.image.height !== height) {
    view.image = new ImageData(width, height);
    view.words = new Uint32Array(view.image.data.buffer);
  }
  const words = view.words;
  const count = Math.min(grey.length, words.length);
  for (let i = 0; i < count; i++) {
    words[i] = 0xff000000 | (grey[i] * 0x010101);
  }
  view.context.putImageData(view.image, 0, 0);
}
