// MCAP files read by the TypeScript reference reader (@mcap/core: the library Foxglove
// reads MCAP files with), for tests/test_foxglove.py. Usage: node read_mcap.js FILE...
// For each file, one JSON object on a single stdout line (an array of them): the indexed
// reader's messages per topic (chunk CRCs validated, each JSON payload parsed as strict
// UTF-8 JSON, log times in order, counts against the statistics, every jsonschema schema
// parsed), its metadata record names, and the stream reader's message count over the
// whole file (every record parsed, CRCs validated); "errors" lists what failed.
// Channels with messageEncoding "cdr" and a "ros2msg" schema are decoded as Foxglove
// Studio does, with Foxglove's own libraries: the schema's .msg text parsed once with
// @foxglove/rosmsg parse(text, { ros2: true }), every message of the topic decoded with
// @foxglove/rosmsg2-serialization's MessageReader. Per such topic, "decoded" holds
// { count, first, last, sums, trailing }: messages decoded, the first and last decoded
// messages (BigInt integers, i.e. int64/uint64, as decimal strings; typed arrays as
// arrays), the sum over all decoded messages of each numeric field (nested fields as
// "a.b"; BigInts added as Number), and how many messages had bytes left after the decode
// (CDR ignores trailing bytes; a sign of a schema/payload mismatch). A schema that does
// not parse, or a message that does not decode, goes into "errors" with its topic.
const fs = require("fs/promises");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");
const { parse: parseMsgDef } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

// A decoded message as plain JSON: BigInt -> decimal string, typed arrays -> arrays.
function plain(v) {
  if (typeof v === "bigint") return v.toString();
  if (ArrayBuffer.isView(v)) return Array.from(v, plain);
  if (Array.isArray(v)) return v.map(plain);
  if (v && typeof v === "object") return Object.fromEntries(Object.entries(v).map(([k, x]) => [k, plain(x)]));
  return v;
}
// Adds each numeric (number or BigInt) field of msg, nested objects as "a.b", into sums.
function addSums(sums, msg, prefix) {
  for (const [k, v] of Object.entries(msg)) {
    const key = prefix + k;
    if (typeof v === "number" || typeof v === "bigint") sums[key] = (sums[key] ?? 0) + Number(v);
    else if (v && typeof v === "object" && !Array.isArray(v) && !ArrayBuffer.isView(v)) addSums(sums, v, key + ".");
  }
}

async function one(path, handlers) {
  const out = { file: path, topics: {}, metadata: [], errors: [], decoded: {} };
  const fh = await fs.open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(fh), decompressHandlers: handlers });
    const counts = {};
    const cdr = new Map(); // channel id -> { topic, reader, state, failed, firstError }
    for (const [id, ch] of reader.channelsById) {
      const s = reader.schemasById.get(ch.schemaId);
      if (ch.messageEncoding !== "cdr" || !s || s.encoding !== "ros2msg") continue;
      try {
        const rd = new MessageReader(parseMsgDef(new TextDecoder().decode(s.data), { ros2: true }));
        cdr.set(id, { topic: ch.topic, reader: rd, state: { count: 0, first: null, last: null, sums: {}, trailing: 0 }, failed: 0, firstError: "" });
      } catch (e) { out.errors.push(`${ch.topic}: schema ${s.name}: ${e.message}`); }
    }
    let prev = -1n;
    for await (const m of reader.readMessages({ validateCrcs: true })) {
      const ch = reader.channelsById.get(m.channelId);
      counts[ch.topic] = (counts[ch.topic] || 0) + 1;
      if (m.logTime < prev) out.errors.push(`log time order at ${ch.topic}`);
      prev = m.logTime;
      if (ch.messageEncoding === "json") JSON.parse(new TextDecoder("utf-8", { fatal: true }).decode(m.data));
      const c = cdr.get(m.channelId);
      if (c) {
        let msg;
        try { msg = c.reader.readMessage(m.data); } catch (e) {
          if (c.failed++ === 0) c.firstError = e.message;
          continue;
        }
        const st = c.state;
        if (st.count++ === 0) st.first = plain(msg);
        st.last = msg;
        if (c.reader.lastReadHadTrailingBytes()) st.trailing++;
        addSums(st.sums, msg, "");
      }
    }
    for (const c of cdr.values()) {
      if (c.failed) out.errors.push(`${c.topic}: ${c.failed} message(s) did not decode: ${c.firstError}`);
      c.state.last = c.state.last === null ? null : plain(c.state.last);
      out.decoded[c.topic] = c.state;
    }
    for (const [id, ch] of reader.channelsById) {
      const want = Number(reader.statistics.channelMessageCounts.get(id) ?? 0n);
      if ((counts[ch.topic] || 0) !== want) out.errors.push(`${ch.topic}: ${counts[ch.topic]} read, statistics ${want}`);
      const s = reader.schemasById.get(ch.schemaId);
      if (s && s.encoding === "jsonschema") JSON.parse(new TextDecoder().decode(s.data));
    }
    for await (const md of reader.readMetadata()) out.metadata.push(md.name);
    out.topics = counts;
  } catch (e) { out.errors.push(`indexed: ${e.message}`); } finally { await fh.close(); }
  try {
    const s = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
    s.append(await fs.readFile(path));
    let n = 0, rec;
    while ((rec = s.nextRecord())) { if (rec.type === "Message") n++; }
    if (!s.done()) out.errors.push("stream: not done");
    out.stream_messages = n;
  } catch (e) { out.errors.push(`stream: ${e.message}`); }
  return out;
}
(async () => {
  const handlers = await loadDecompressHandlers();
  const res = [];
  for (const p of process.argv.slice(2)) res.push(await one(p, handlers));
  console.log(JSON.stringify(res));
})();
