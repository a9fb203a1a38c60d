// Reads an MCAP file with the TypeScript reference reader (@mcap/core) and prints what it sees as JSON.
//
//   node tests/interop/read_mcap.mjs FILE.mcap
//
// Two passes: McapIndexedReader through the summary (random access on the file), then McapStreamReader
// over the whole file, record by record, to check that it parses end to end (CRCs validated in both).
// Exit code 0 with the JSON on stdout, or 1 with the error on stderr.
import { open } from "node:fs/promises";
import { createReadStream } from "node:fs";

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import zstdModule from "@foxglove/wasm-zstd";
import lz4Module from "@foxglove/wasm-lz4";

const unwrap = (mod) => (mod != null && typeof mod === "object" && mod.default != null ? mod.default : mod);

// The same handlers @mcap/support's loadDecompressHandlers() builds (without bz2, which MCAP chunks never use).
async function decompressHandlers() {
  const zstd = unwrap(zstdModule);
  const lz4 = unwrap(lz4Module);
  await Promise.all([zstd.isLoaded, lz4.isLoaded]);
  return {
    zstd: (buffer, size) => new Uint8Array(zstd.decompress(buffer, Number(size))),
    lz4: (buffer, size) => new Uint8Array(lz4(buffer, Number(size))),
  };
}

// An IReadable over a node file handle.
function fileReadable(handle, size) {
  return {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      let done = 0;
      while (done < buf.length) {
        const { bytesRead } = await handle.read(buf, done, buf.length - done, Number(offset) + done);
        if (bytesRead === 0) {
          throw new Error(`read past the end of the file at ${Number(offset) + done}`);
        }
        done += bytesRead;
      }
      return buf;
    },
  };
}

const isAnnotations = (topic) => topic.endsWith("/agrisort/annotations");

async function indexedPass(path, handlers) {
  const handle = await open(path, "r");
  try {
    const { size } = await handle.stat();
    const reader = await McapIndexedReader.Initialize({
      readable: fileReadable(handle, size),
      decompressHandlers: handlers,
    });
    const counts = {};
    const firstLog = {};
    const lastLog = {};
    const firstAnnotationBytes = {};
    let previous = -1n;
    let ordered = true;
    let total = 0;
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      const channel = reader.channelsById.get(msg.channelId);
      if (channel === undefined) {
        throw new Error(`message on unknown channel ${msg.channelId}`);
      }
      const topic = channel.topic;
      counts[topic] = (counts[topic] ?? 0) + 1;
      if (firstLog[topic] === undefined) {
        firstLog[topic] = msg.logTime.toString();
        if (isAnnotations(topic)) {
          firstAnnotationBytes[topic] = msg.data.byteLength;
        }
      }
      lastLog[topic] = msg.logTime.toString();
      if (msg.logTime < previous) {
        ordered = false;
      }
      previous = msg.logTime;
      total += 1;
    }
    const metadata = [];
    for await (const md of reader.readMetadata()) {
      metadata.push({ name: md.name, keys: [...md.metadata.keys()].sort() });
    }
    const attachments = [];
    for await (const att of reader.readAttachments({ validateCrcs: true })) {
      attachments.push({ name: att.name, mediaType: att.mediaType, bytes: att.data.byteLength });
    }
    return {
      profile: reader.header.profile,
      library: reader.header.library,
      schemas: [...reader.schemasById.values()]
        .map((s) => ({ id: s.id, name: s.name, encoding: s.encoding, bytes: s.data.byteLength }))
        .sort((a, b) => a.id - b.id),
      channels: [...reader.channelsById.values()]
        .map((c) => ({
          id: c.id,
          topic: c.topic,
          messageEncoding: c.messageEncoding,
          schemaId: c.schemaId,
          schemaName: reader.schemasById.get(c.schemaId)?.name ?? "",
        }))
        .sort((a, b) => a.id - b.id),
      chunks: reader.chunkIndexes.length,
      compressions: [...new Set(reader.chunkIndexes.map((c) => c.compression))].sort(),
      statisticsMessageCount: reader.statistics?.messageCount?.toString() ?? null,
      messageCount: total,
      logTimeOrdered: ordered,
      counts,
      firstLogTime: firstLog,
      lastLogTime: lastLog,
      firstAnnotationBytes,
      metadata,
      attachments,
    };
  } finally {
    await handle.close();
  }
}

async function streamPass(path, handlers) {
  const reader = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
  const records = {};
  const counts = {};
  const topics = new Map();
  for await (const data of createReadStream(path, { highWaterMark: 64 * 1024 })) {
    reader.append(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
    for (let rec; (rec = reader.nextRecord()); ) {
      records[rec.type] = (records[rec.type] ?? 0) + 1;
      if (rec.type === "Channel") {
        topics.set(rec.id, rec.topic);
      } else if (rec.type === "Message") {
        const topic = topics.get(rec.channelId) ?? `#${rec.channelId}`;
        counts[topic] = (counts[topic] ?? 0) + 1;
      }
    }
  }
  return { done: reader.done(), bytesRemaining: reader.bytesRemaining(), records, counts };
}

async function main() {
  const path = process.argv[2];
  if (!path) {
    throw new Error("usage: node read_mcap.mjs FILE.mcap");
  }
  const handlers = await decompressHandlers();
  const indexed = await indexedPass(path, handlers);
  const stream = await streamPass(path, handlers);
  process.stdout.write(`${JSON.stringify({ ...indexed, stream })}\n`);
}

main().catch((err) => {
  process.stderr.write(`read_mcap.mjs: ${err?.stack ?? err}\n`);
  process.exit(1);
});
