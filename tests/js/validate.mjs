// Validate a .glb/.gltf with the Khronos glTF validator; print its JSON report on stdout.
// Usage: node tests/js/validate.mjs FILE [MAX_ISSUES]
// Exit 0 when the validator ran (whatever it found), 1 when it could not run.
import fs from 'node:fs';
import path from 'node:path';
import validator from 'gltf-validator';

const file = process.argv[2];
const maxIssues = Number(process.argv[3] ?? 200);
const bytes = new Uint8Array(fs.readFileSync(file));
const dir = path.dirname(path.resolve(file));
validator.validateBytes(bytes, {
  uri: path.basename(file),
  maxIssues,
  externalResourceFunction: (uri) => new Promise((resolve, reject) => {
    fs.readFile(path.resolve(dir, decodeURIComponent(uri)), (err, data) => {
      if (err) { reject(err.toString()); } else { resolve(new Uint8Array(data)); }
    });
  }),
}).then((report) => {
  process.stdout.write(JSON.stringify(report));
}, (err) => {
  process.stderr.write(String(err) + '\n');
  process.exit(1);
});
