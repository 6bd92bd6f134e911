// Validates the glTF files that the Rust tests write (`motion.glb` from
// `tests/fit.rs`'s fitted walk, and `walk.glb`, the CMU walk with its contact
// and untangling morph targets, when present) in the directory given, with
// the Khronos glTF validator (npm `gltf-validator`), and checks each one's
// joints, frame count and morph targets against its `…_expected.json`. `cargo xtask test` runs
// this after the Rust tests; exits 1 on any validation error or mismatch.
import { existsSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { createRequire } from "node:module";

const require = createRequire(process.env.GLTF_VALIDATOR_DIR + "/");
const validator = require("gltf-validator");

const directory = process.argv[2];
let failed = false;
for (const [file, expectations] of [
  ["motion.glb", "gltf_expected.json"],
  ["walk.glb", "walk_expected.json"],
]) {
  if (file !== "motion.glb" && !existsSync(join(directory, file))) continue;
  failed = (await check(file, expectations)) || failed;
}
process.exit(failed ? 1 : 0);

async function check(file, expectations) {
  const bytes = new Uint8Array(readFileSync(join(directory, file)));
  const expected = JSON.parse(readFileSync(join(directory, expectations), "utf8"));
  const report = await validator.validateBytes(bytes, { maxIssues: 100 });
  const { numErrors, numWarnings, numInfos } = report.issues;
  const byCode = new Map();
  for (const message of report.issues.messages) {
    if (message.severity <= 1) {
      const seen = byCode.get(message.code) ?? { count: 0, first: message };
      seen.count += 1;
      byCode.set(message.code, seen);
    }
  }
  for (const [code, { count, first }] of byCode) {
    const kind = first.severity === 0 ? "error" : "warning";
    console.log(`  ${kind} ${code} ×${count}, first: ${first.message} (${first.pointer ?? ""})`);
  }
  const info = report.info ?? {};
  console.log(
    `${file}: glTF validator ${report.validatorVersion}: ${numErrors} errors, ${numWarnings} warnings, ` +
      `${numInfos} infos; ${info.totalTriangleCount ?? "?"} triangles, ${info.animationCount ?? "?"} animation(s)`,
  );
  // Joint names and frame count, read from the file itself.
  const jsonLength = new DataView(bytes.buffer).getUint32(12, true);
  const gltf = JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + jsonLength)));
  const names = new Set(gltf.nodes.map((node) => node.name));
  const missing = expected.joints.filter((name) => !names.has(name));
  const input = gltf.animations[0].samplers[0].input;
  const frames = gltf.accessors[input].count;
  if (missing.length > 0) {
    console.log(`joints missing from the glTF: ${missing.join(", ")}`);
  }
  if (frames !== expected.frames) {
    console.log(`the glTF animates ${frames} frames, the BVH has ${expected.frames}`);
  }
  const targets = gltf.meshes[0].primitives[0].targets?.length ?? 0;
  const targetsWrong = expected.targets !== undefined && targets !== expected.targets;
  if (targetsWrong) {
    console.log(`the glTF has ${targets} morph targets, expected ${expected.targets}`);
  }
  return numErrors > 0 || missing.length > 0 || frames !== expected.frames || targetsWrong;
}
