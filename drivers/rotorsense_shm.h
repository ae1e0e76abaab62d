/*
 * rotorsense_shm.h - the shared-memory link between a DAQ process and rotorsense's loop (rt-loop --driver shm).
 *
 * Layout version 1. The Python side is drivers/shm_layout.py (the layout) and drivers/shm_ring.py (the slot
 * rules); docs/wire-formats.md, "Shared memory", describes both. Every field is a little-endian 64-bit word.
 *
 * The DAQ process (this header's user) creates the segment: a file under /dev/shm of rs_shm_total_bytes()
 * bytes, writes the header with the rig's contract hash (the SHA-256 of the contract text of
 * docs/wire-formats.md: layout version, rate, input and command channel names in order; `rt-layout --json`
 * prints it as links.shm.contract_sha256), sets writer_state to RS_WRITER_STREAMING, then per sample calls
 * rs_shm_write_sample() and takes the rig PC's commands with rs_shm_read_command(). At its end it sets
 * writer_state to RS_WRITER_ENDED and removes the file. One reader (one rig PC) at a time.
 *
 * Ordering: a slot carries a begin and an end stamp, both the block's number k (from 1). The writer stores
 * begin, a release fence, the payload, a release fence, end, a release fence, then the ring's published
 * count. A reader that sees end == k before copying and begin == k after it (acquire fences between) holds a
 * whole block; end > k or a changed begin: it was overwritten (the reader lapped); published but end < k:
 * torn (a writer that never finished it).
 */
#ifndef ROTORSENSE_SHM_H
#define ROTORSENSE_SHM_H

#include <stdint.h>
#include <string.h>

#define RS_SHM_MAGIC "RSNSSHM1"
#define RS_SHM_VERSION 1
#define RS_SHM_HEADER_BYTES 512
#define RS_SHM_SLOT_VALUES 3 /* words before the values: begin, index, stamp_ns */

enum { RS_WRITER_PREPARING = 0, RS_WRITER_STREAMING = 1, RS_WRITER_ENDED = 2 };
enum { RS_READER_NONE = 0, RS_READER_ATTACHED = 1, RS_READER_RUNNING = 2, RS_READER_LEFT = 3 };
enum { RS_READ_OK = 0, RS_READ_TORN = 1, RS_READ_OVERWRITTEN = 2, RS_READ_NONE = 3 };

typedef struct {
    char magic[8];                 /* word 0: "RSNSSHM1", written last when the segment is made */
    int64_t version;               /* 1 */
    int64_t header_bytes;          /* 512 */
    uint8_t rig_hash[32];          /* words 3-6: SHA-256 of the link contract (rt-layout prints it) */
    double rate_hz;                /* word 7 */
    int64_t in_channels;           /* word 8: values per input slot (the rig's link frame, in order) */
    int64_t out_channels;          /* word 9: values per command slot (one voltage per actuator) */
    int64_t in_slots, out_slots;   /* words 10, 11: each ring holds at least 100 ms */
    int64_t in_offset, out_offset; /* words 12, 13: bytes from the segment's start */
    int64_t in_slot_words, out_slot_words; /* words 14, 15: RS_SHM_SLOT_VALUES + channels + 1, to 8 words */
    int64_t total_bytes;           /* word 16 */
    int64_t writer_pid;            /* word 17 */
    int64_t writer_state;          /* word 18: RS_WRITER_* */
    int64_t reserved0[13];         /* words 19-31 */
    int64_t in_published;          /* word 32 (its own cache line, the DAQ's): input blocks published */
    int64_t writer_heartbeat_ns;   /* word 33: CLOCK_MONOTONIC of the newest sample */
    int64_t reserved1[6];
    int64_t out_published;         /* word 40 (the rig PC's line): command blocks published */
    int64_t reader_heartbeat_ns;   /* word 41 */
    int64_t reader_pid;            /* word 42 */
    int64_t reader_state;          /* word 43: RS_READER_* */
    int64_t reserved2[20];         /* to 512 bytes */
} rs_shm_header;

_Static_assert(sizeof(rs_shm_header) == RS_SHM_HEADER_BYTES, "the header is 512 bytes");

static inline int64_t rs_shm_slot_words(int64_t channels) {
    int64_t used = RS_SHM_SLOT_VALUES + channels + 1;
    return (used + 7) / 8 * 8;
}

static inline int64_t rs_shm_total_bytes(int64_t in_channels, int64_t out_channels, int64_t in_slots,
                                         int64_t out_slots) {
    return RS_SHM_HEADER_BYTES + 8 * (in_slots * rs_shm_slot_words(in_channels)
                                      + out_slots * rs_shm_slot_words(out_channels));
}

/* Fill a header for a segment just mapped (zeroed) at `base`; the magic is written last. */
static inline void rs_shm_init_header(void *base, const uint8_t rig_hash[32], double rate_hz, int64_t in_channels,
                                      int64_t out_channels, int64_t in_slots, int64_t out_slots, int64_t pid) {
    rs_shm_header *h = (rs_shm_header *)base;
    h->version = RS_SHM_VERSION;
    h->header_bytes = RS_SHM_HEADER_BYTES;
    memcpy(h->rig_hash, rig_hash, 32);
    h->rate_hz = rate_hz;
    h->in_channels = in_channels;
    h->out_channels = out_channels;
    h->in_slots = in_slots;
    h->out_slots = out_slots;
    h->in_slot_words = rs_shm_slot_words(in_channels);
    h->out_slot_words = rs_shm_slot_words(out_channels);
    h->in_offset = RS_SHM_HEADER_BYTES;
    h->out_offset = RS_SHM_HEADER_BYTES + 8 * in_slots * h->in_slot_words;
    h->total_bytes = rs_shm_total_bytes(in_channels, out_channels, in_slots, out_slots);
    h->writer_pid = pid;
    h->writer_state = RS_WRITER_PREPARING;
    __atomic_thread_fence(__ATOMIC_RELEASE);
    memcpy(h->magic, RS_SHM_MAGIC, 8);
}

static inline int64_t *rs_shm_in_slot(void *base, int64_t k) {
    rs_shm_header *h = (rs_shm_header *)base;
    return (int64_t *)((char *)base + h->in_offset) + ((k - 1) % h->in_slots) * h->in_slot_words;
}

static inline int64_t *rs_shm_out_slot(void *base, int64_t k) {
    rs_shm_header *h = (rs_shm_header *)base;
    return (int64_t *)((char *)base + h->out_offset) + ((k - 1) % h->out_slots) * h->out_slot_words;
}

/* Write sample `index` (values: in_channels doubles, in the contract's order) as input block k and publish it. */
static inline void rs_shm_write_sample(void *base, int64_t k, int64_t index, int64_t stamp_ns, const double *values) {
    rs_shm_header *h = (rs_shm_header *)base;
    int64_t *slot = rs_shm_in_slot(base, k);
    __atomic_store_n(&slot[0], k, __ATOMIC_RELAXED);
    __atomic_thread_fence(__ATOMIC_RELEASE);
    slot[1] = index;
    slot[2] = stamp_ns;
    memcpy(&slot[RS_SHM_SLOT_VALUES], values, 8 * (size_t)h->in_channels);
    __atomic_thread_fence(__ATOMIC_RELEASE);
    __atomic_store_n(&slot[RS_SHM_SLOT_VALUES + h->in_channels], k, __ATOMIC_RELAXED);
    __atomic_store_n(&h->in_published, k, __ATOMIC_RELEASE);
    __atomic_store_n(&h->writer_heartbeat_ns, stamp_ns, __ATOMIC_RELAXED);
}

/* Read command block k (k <= out_published) into `index` (the input sample it answers), `stamp_ns` (that
 * sample's stamp) and `values` (out_channels doubles, V). RS_READ_NONE: not published yet. */
static inline int rs_shm_read_command(void *base, int64_t k, int64_t *index, int64_t *stamp_ns, double *values) {
    rs_shm_header *h = (rs_shm_header *)base;
    if (__atomic_load_n(&h->out_published, __ATOMIC_ACQUIRE) < k)
        return RS_READ_NONE;
    int64_t *slot = rs_shm_out_slot(base, k);
    int64_t end = __atomic_load_n(&slot[RS_SHM_SLOT_VALUES + h->out_channels], __ATOMIC_ACQUIRE);
    if (end > k)
        return RS_READ_OVERWRITTEN;
    if (end != k)
        return RS_READ_TORN;
    *index = slot[1];
    *stamp_ns = slot[2];
    memcpy(values, &slot[RS_SHM_SLOT_VALUES], 8 * (size_t)h->out_channels);
    __atomic_thread_fence(__ATOMIC_ACQUIRE);
    if (__atomic_load_n(&slot[0], __ATOMIC_RELAXED) != k)
        return RS_READ_OVERWRITTEN;
    return RS_READ_OK;
}

#endif /* ROTORSENSE_SHM_H */
