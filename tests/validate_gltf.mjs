// Runs the Khronos glTF validator (npm package `gltf-validator`, see tests/package.json) on one
// .gltf/.glb file and prints a summary of its report as JSON:
//   {"numErrors":0,"numWarnings":0,"numInfos":1,"numHints":0,"messages":[...]}
// Exit status: 0 when the report has no errors, 1 when it has errors, 2 when the file could not
// be read or the validator refused it (not glTF at all).
//
// Usage: node tests/validate_gltf.mjs FILE      (after `cd tests && npm ci`)
import { readFile } from "node:fs/promises";
import path from "node:path";
import { createRequire } from "node:module";

const require = createRequire(import.meta.url);
const validator = require("gltf-validator");

const file = process.argv[2];
if (!file || process.argv.length > 3) {
  console.error("usage: node tests/validate_gltf.mjs FILE");
  process.exit(2);
}

try {
  const bytes = await readFile(file);
  const dir = path.dirname(path.resolve(file));
  const report = await validator.validateBytes(new Uint8Array(bytes), {
    uri: path.basename(file),
    maxIssues: 0,
    writeTimestamp: false,
    externalResourceFunction: async (uri) =>
      new Uint8Array(await readFile(path.resolve(dir, decodeURIComponent(uri)))),
  });
  const issues = report.issues;
  const summary = {
    numErrors: issues.numErrors,
    numWarnings: issues.numWarnings,
    numInfos: issues.numInfos,
    numHints: issues.numHints,
    messages: issues.messages.map((m) => ({
      code: m.code,
      severity: ["error", "warning", "info", "hint"][m.severity] ?? m.severity,
      pointer: m.pointer ?? m.offset,
      message: m.message,
    })),
  };
  console.log(JSON.stringify(summary));
  process.exit(issues.numErrors > 0 ? 1 : 0);
} catch (e) {
  console.error(`${file}: ${e}`);
  process.exit(2);
}
