// Validate a GLB with the Khronos glTF validator; print its JSON report on stdout.
// Usage: node validate_gltf.cjs NODE_MODULES_DIR FILE.glb
const path = require("path");
const fs = require("fs");
const validator = require(path.join(process.argv[2], "gltf-validator"));
const file = process.argv[3];
const data = new Uint8Array(fs.readFileSync(file));
validator
  .validateBytes(data, { uri: path.basename(file), maxIssues: 200 })
  .then((report) => {
    process.stdout.write(JSON.stringify(report));
  })
  .catch((err) => {
    process.stderr.write(String(err) + "\n");
    process.exit(2);
  });
