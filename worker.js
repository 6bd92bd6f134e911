// The solver's Web Worker: the same wasm module as the page, started in
// worker mode (web::worker). The page posts jobs; see web/src/worker_protocol/mod.rs.
import init, { worker_start } from './pkg/web.js';

await init();
worker_start();
