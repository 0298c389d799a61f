// Reads an MCAP file as Foxglove does: @mcap/core's McapIndexedReader, which finds the
// messages through the summary's chunk indexes and each chunk's message indexes, with
// zstd chunks decompressed by fzstd. Prints one JSON line: the chunks, their compressions,
// the messages of each topic, and whether they came in log-time order.
// Usage: NODE_PATH=<node_modules with @mcap/core and fzstd> node read-mcap.cjs FILE
const { McapIndexedReader } = require("@mcap/core");
const { decompress } = require("fzstd");
const fs = require("node:fs/promises");

async function main(path) {
  const file = await fs.open(path, "r");
  const size = (await file.stat()).size;
  const readable = {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = Buffer.alloc(Number(length));
      await file.read(buf, 0, Number(length), Number(offset));
      return new Uint8Array(buf.buffer, buf.byteOffset, buf.length);
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
  });
  const counts = {};
  let last = -1n;
  let ordered = true;
  for await (const m of reader.readMessages()) {
    const topic = reader.channelsById.get(m.channelId).topic;
    counts[topic] = (counts[topic] ?? 0) + 1;
    ordered = ordered && m.logTime >= last;
    last = m.logTime;
  }
  const compression = [...new Set(reader.chunkIndexes.map((c) => c.compression))];
  console.log(JSON.stringify({ chunks: reader.chunkIndexes.length, compression, counts, ordered }));
  await file.close();
}

main(process.argv[2]).catch((e) => {
  console.error(`${process.argv[2]}: ${e.message}`);
  process.exit(1);
});
