// The camera views' image layer, painted off the page's main thread (see
// web/src/camera_views.rs). The page transfers each view's image canvas here
// once ({kind: 'canvas'}), then posts what it should show: grey pixels
// ({kind: 'grey'}, one byte per pixel), a decoded preview ({kind: 'bitmap'},
// drawn at the canvas's size) or nothing ({kind: 'clear'}). Each is answered
// with {kind: 'painted'}, and the page sends a camera's next image only then:
// the newest image wins, none queue up here.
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
  const view = views[data.camera];
  if (view) {
    switch (data.kind) {
      case 'grey':
        paintGrey(view, data.width, data.height, new Uint8Array(data.pixels));
        break;
      case 'bitmap':
        view.context.drawImage(data.bitmap, 0, 0, view.canvas.width, view.canvas.height);
        data.bitmap.close();
        break;
      case 'clear':
        view.context.fillStyle = '#000';
        view.context.fillRect(0, 0, view.canvas.width, view.canvas.height);
        break;
      default:
        console.warn(`bodycap paint worker: unknown message kind ${data.kind}`);
    }
  } else {
    console.warn(`bodycap paint worker: no canvas for camera ${data.camera}`);
  }
  postMessage({ kind: 'painted', camera: data.camera });
};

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
