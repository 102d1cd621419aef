// A Foxglove WebSocket client driven line by line: Foxglove's own client library (@foxglove/ws-protocol
// over `ws`, subprotocol foxglove.sdk.v1 as foxglove-sdk's server speaks it), messages decoded with
// @foxglove/rosmsg + @foxglove/rosmsg2-serialization and encoded with its MessageWriter.
// usage: NODE_PATH=<cache>/node_modules node client.cjs ws://127.0.0.1:PORT
// stdin: one JSON command per line; stdout: one JSON event per line (see test/test_foxglove.py).
// (versions pinned by package.json / package-lock.json next to this file; the test runs npm ci)
const readline = require("readline");
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader, MessageWriter } = require("@foxglove/rosmsg2-serialization");

const url = process.argv[2];
const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const emit = (obj) => process.stdout.write(JSON.stringify(obj) + "\n");
const channels = new Map(); // topic -> channel
const readers = new Map(); // channel id -> MessageReader
const subs = new Map(); // subscription id -> topic
const clientChannels = new Map(); // topic -> client channel id
const writers = new Map(); // topic -> MessageWriter
const services = new Map(); // name -> service
const responseReaders = new Map(); // call id -> MessageReader of the response
let counts = {};

function summary(topic, msg) {
  if (msg.width !== undefined && msg.point_step !== undefined) {  // PointCloud2: per-component centroids
    const n = msg.width * msg.height;
    const dv = new DataView(msg.data.buffer, msg.data.byteOffset, msg.data.byteLength);
    const sums = {};
    for (let i = 0; i < n; i++) {
      const o = i * msg.point_step;
      const c = dv.getUint16(o + 28, true);
      const s = sums[c] || (sums[c] = [0, 0, 0, 0, 0, 0, 0]);
      for (let k = 0; k < 6; k++) s[k] += dv.getFloat32(o + 4 * k, true);
      s[6]++;
    }
    const centroids = {};
    const velocities = {};  // mean velocity per component
    for (const [c, s] of Object.entries(sums)) {
      centroids[c] = [s[0] / s[6], s[1] / s[6], s[2] / s[6]];
      velocities[c] = [s[3] / s[6], s[4] / s[6], s[5] / s[6]];
    }
    return { points: n, frame: msg.header.frame_id, stamp: msg.header.stamp, centroids, velocities };
  }
  if (msg.markers !== undefined) return { markers: msg.markers.length };
  if (msg.status !== undefined) {
    const values = {};
    for (const kv of msg.status[0].values) values[kv.key] = kv.value;
    return { values, level: msg.status[0].level };
  }
  if (msg.clock !== undefined) return { clock: msg.clock };
  if (msg.transforms !== undefined) {  // tf2_msgs/TFMessage
    return { transforms: msg.transforms.map((t) => ({ parent: t.header.frame_id, child: t.child_frame_id,
      translation: [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z] })) };
  }
  if (msg.name !== undefined && msg.position !== undefined) {  // sensor_msgs/JointState
    return { names: msg.name, positions: Array.from(msg.position) };
  }
  if (typeof msg.data === "string") return { text: msg.data.slice(0, 200000) };  // std_msgs/String
  return {};
}

client.on("open", () => emit({ ev: "open" }));
client.on("error", (e) => emit({ ev: "error", text: String(e && e.message || e) }));
client.on("close", () => { emit({ ev: "close" }); process.exit(0); });
client.on("serverInfo", (info) => emit({ ev: "serverInfo", name: info.name, capabilities: info.capabilities,
                                         supportedEncodings: info.supportedEncodings }));
client.on("status", (s) => emit({ ev: "status", level: s.level, message: s.message }));
client.on("time", (t) => { counts.time = (counts.time || 0) + 1; if (counts.time % 10 === 1) emit({ ev: "time", time: String(t.timestamp) }); });
client.on("advertise", (list) => {
  for (const ch of list) {
    channels.set(ch.topic, ch);
    try {
      readers.set(ch.id, new MessageReader(parse(ch.schema, { ros2: true })));
    } catch (e) {
      emit({ ev: "error", text: `schema of ${ch.topic}: ${e}` });
    }
  }
  emit({ ev: "advertise", channels: list.map((c) => ({ topic: c.topic, encoding: c.encoding, schemaName: c.schemaName,
                                                       schemaEncoding: c.schemaEncoding, schemaLength: c.schema.length })) });
});
client.on("advertiseServices", (list) => {
  for (const s of list) services.set(s.name, s);
  emit({ ev: "services", services: list.map((s) => ({ name: s.name, type: s.type })) });
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = subs.get(subscriptionId);
  const ch = channels.get(topic);
  counts[topic] = (counts[topic] || 0) + 1;
  if (quiet.has(topic)) return;  // counted only (a benchmark's subscriber)
  try {
    const msg = readers.get(ch.id).readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
    emit({ ev: "message", topic, n: counts[topic], ...summary(topic, msg) });
  } catch (e) {
    emit({ ev: "error", text: `decoding ${topic}: ${e}` });
  }
});
client.on("fetchAssetResponse", (r) => emit({ ev: "asset", requestId: r.requestId, status: r.status,
                                               length: r.data ? r.data.byteLength : 0, error: r.error || "" }));
client.on("parameterValues", (p) => emit({ ev: "parameters", id: p.id,
                                            parameters: Object.fromEntries(p.parameters.map((x) => [x.name, x.value])) }));
client.on("serviceCallResponse", (r) => {
  let body;
  const reader = responseReaders.get(r.callId);
  if (r.encoding === "cdr" && reader) {
    body = reader.readMessage(new Uint8Array(r.data.buffer, r.data.byteOffset, r.data.byteLength));
  } else {
    const text = new TextDecoder().decode(r.data);
    try { body = JSON.parse(text); } catch (e) { body = { raw: Buffer.from(r.data).toString("base64") }; }
  }
  emit({ ev: "response", callId: r.callId, encoding: r.encoding, body });
});
client.on("serviceCallFailure", (f) => emit({ ev: "callFailure", callId: f.callId, message: f.message }));

const quiet = new Set();
let callId = 0;
const rl = readline.createInterface({ input: process.stdin });
rl.on("line", (line) => {
  const cmd = JSON.parse(line);
  try {
    if (cmd.op === "subscribe") {
      const ch = channels.get(cmd.topic);
      subs.set(client.subscribe(ch.id), cmd.topic);
      if (cmd.quiet) quiet.add(cmd.topic);
    } else if (cmd.op === "counts") {
      emit({ ev: "counts", counts });
    } else if (cmd.op === "advertise") {
      clientChannels.set(cmd.topic, client.advertise({ topic: cmd.topic, encoding: cmd.encoding,
                                                         schemaName: cmd.schemaName, schema: cmd.schema }));
      if (cmd.schema) writers.set(cmd.topic, new MessageWriter(parse(cmd.schema, { ros2: true })));
    } else if (cmd.op === "publish") {
      const id = clientChannels.get(cmd.topic);
      let bytes;
      if (cmd.raw !== undefined) bytes = Buffer.from(cmd.raw, "base64");
      else if (cmd.cdr !== undefined) bytes = writers.get(cmd.topic).writeMessage(cmd.cdr);
      else bytes = new TextEncoder().encode(typeof cmd.json === "string" ? cmd.json : JSON.stringify(cmd.json));
      for (let i = 0; i < (cmd.repeat || 1); i++) client.sendMessage(id, new Uint8Array(bytes));  // a burst
    } else if (cmd.op === "call") {
      const s = services.get(cmd.service);
      callId += 1;
      // the service's own request encoding (cdr with a ros2msg schema, as the app's Service Call panel does)
      const req = s.request;
      let data;
      if (req && req.encoding === "cdr") {
        data = req.schema.trim() ? new MessageWriter(parse(req.schema, { ros2: true })).writeMessage(cmd.request || {})
          : new Uint8Array([0, 1, 0, 0]);
        responseReaders.set(callId, new MessageReader(parse(s.response.schema, { ros2: true })));
      } else {
        data = new TextEncoder().encode(JSON.stringify(cmd.request || {}));
      }
      client.sendServiceCallRequest({ serviceId: s.id, callId, encoding: req ? req.encoding : "json", data });
      emit({ ev: "called", service: cmd.service, callId });
    } else if (cmd.op === "fetchAsset") {
      client.fetchAsset(cmd.uri, cmd.requestId);
    } else if (cmd.op === "getParameters") {
      client.getParameters(cmd.names || [], cmd.id || "get");
    } else if (cmd.op === "setParameters") {
      client.setParameters(cmd.parameters, cmd.id || "set");
    } else if (cmd.op === "close") {
      client.close();
    } else if (cmd.op === "pause") {  // stop reading: the server's sends back up in the socket and its queue
      ws._socket.pause();
      emit({ ev: "paused" });
    } else if (cmd.op === "resume") {
      ws._socket.resume();
      emit({ ev: "resumed" });
    }
  } catch (e) {
    emit({ ev: "error", text: `${cmd.op}: ${e}` });
  }
});
