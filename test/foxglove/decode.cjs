// Decode an MCAP file the way Foxglove does: @mcap/core's indexed reader (summary, chunk and
// message indexes), @foxglove/rosmsg to parse each `ros2msg` schema, and
// @foxglove/rosmsg2-serialization to decode every CDR message.
// usage: NODE_PATH=<cache>/node_modules node decode.cjs FILE.mcap  -> JSON on stdout
// (versions pinned by package.json / package-lock.json next to this file; test_record.py runs npm ci)
const fs = require("fs");
const { McapIndexedReader } = require("@mcap/core");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

async function main() {
  const fd = fs.openSync(process.argv[2], "r");
  const size = fs.fstatSync(fd).size;
  const readable = {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = Buffer.alloc(Number(length));
      fs.readSync(fd, buf, 0, Number(length), Number(offset));
      return new Uint8Array(buf.buffer, buf.byteOffset, buf.byteLength);
    },
  };
  const reader = await McapIndexedReader.Initialize({ readable });
  const out = { profile: reader.header.profile, channels: {}, errors: [] };
  const readers = new Map();
  for (const [id, ch] of reader.channelsById) {
    const schema = reader.schemasById.get(ch.schemaId);
    out.channels[ch.topic] = {
      schema: schema.name, schemaEncoding: schema.encoding, messageEncoding: ch.messageEncoding,
      metadataKeys: [...ch.metadata.keys()].sort(), count: 0, stampMismatches: 0, first: null,
    };
    const text = new TextDecoder().decode(schema.data);
    readers.set(id, new MessageReader(parse(text, { ros2: true })));
  }
  for await (const msg of reader.readMessages()) {
    const ch = reader.channelsById.get(msg.channelId);
    const info = out.channels[ch.topic];
    let decoded;
    try {
      decoded = readers.get(msg.channelId).readMessage(msg.data);
    } catch (e) {
      out.errors.push(`${ch.topic}@${msg.logTime}: ${e}`);
      continue;
    }
    info.count += 1;
    // header stamps (or /clock's clock) must equal the log time
    let stamp = null;
    if (decoded.header && decoded.header.stamp) stamp = decoded.header.stamp;
    else if (decoded.clock) stamp = decoded.clock;
    else if (decoded.markers && decoded.markers.length) stamp = decoded.markers[0].header.stamp;
    if (stamp) {
      const ns = BigInt(stamp.sec) * 1000000000n + BigInt(stamp.nanosec);
      if (ns !== msg.logTime) info.stampMismatches += 1;
    }
    if (info.first === null) {
      info.first = {
        logTime: msg.logTime.toString(),
        keys: Object.keys(decoded).sort(),
        width: decoded.width, markers: decoded.markers ? decoded.markers.length : undefined,
        status: decoded.status ? decoded.status.length : undefined,
      };
    }
  }
  out.metadata = reader.metadataIndexes.map((m) => m.name);
  out.statistics = reader.statistics ? Number(reader.statistics.messageCount) : null;
  process.stdout.write(JSON.stringify(out));
}

main().catch((e) => {
  process.stderr.write(String(e && e.stack ? e.stack : e));
  process.exit(1);
});
