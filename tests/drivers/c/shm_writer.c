/*
 * A DAQ written in C against drivers/rotorsense_shm.h, for tests/drivers/test_shm_c_writer.py.
 *
 *   shm_writer PATH HASH_HEX RATE_HZ IN_CHANNELS OUT_CHANNELS SLOTS SAMPLES
 *   shm_writer PATH HASH_HEX RATE_HZ IN_CHANNELS OUT_CHANNELS SLOTS SAMPLES FRAME TIME_COL ANGLE_COL SPEED_COL
 *              SPIKE_AFTER SPIKE_COL SPIKE_VALUE
 *
 * Creates the segment, streams SAMPLES samples in real time (value j of sample i: i + j / 1000), takes the
 * commands the rig PC writes back (it answers sample i with i + a / 100 for actuator a) and prints one JSON
 * line: samples written, commands read, commands whose values or stamps are not the expected ones.
 *
 * With FRAME (IN_CHANNELS comma-separated values) it streams that frame instead, a rig at a steady speed: the
 * time column is i / RATE_HZ, the angle advances at the speed column's rpm; SPIKE_AFTER samples after the rig
 * PC first reads, one sample carries SPIKE_VALUE in SPIKE_COL; it ends once the rig PC has left (or after
 * SAMPLES) and prints: samples written, the spiked sample's index, commands read, and the lowest and highest
 * command value answering the spiked sample or one of the SPIKE_AFTER after it.
 */
#define _GNU_SOURCE
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "rotorsense_shm.h"

static int64_t now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

typedef struct {
    int64_t next, commands, wrong, torn;
    int64_t spiked_at;            /* steady mode: the spiked sample's index, -1 before */
    int64_t window;               /* steady mode: the samples from it whose commands are watched */
    double after_low, after_high; /* steady mode: the lowest and highest of those commands */
} tally;

/* Take every command the rig PC has written; check each against the rule of the mode. ``newest``: the newest
 * sample written (a command answers one already written), -1 once the stream has ended. */
static void take_commands(void *base, int steady, const int64_t *stamps, int64_t newest, int64_t out_channels,
                          double *command, tally *t) {
    for (;;) {
        int64_t index, echoed;
        int status = rs_shm_read_command(base, t->next, &index, &echoed, command);
        if (status == RS_READ_NONE)
            return;
        t->next++;
        if (status != RS_READ_OK) {
            t->torn++;
            continue;
        }
        t->commands++;
        if (steady) {
            if (t->spiked_at >= 0 && index >= t->spiked_at && index < t->spiked_at + t->window)
                for (int64_t a = 0; a < out_channels; a++) {
                    t->after_low = fmin(t->after_low, command[a]);
                    t->after_high = fmax(t->after_high, command[a]);
                }
            continue;
        }
        int ok = index >= 0 && (newest < 0 || index <= newest) && echoed == stamps[index % 4096];
        for (int64_t a = 0; a < out_channels; a++)
            ok = ok && command[a] == (double)index + (double)a / 100.0;
        t->wrong += !ok;
    }
}

int main(int argc, char **argv) {
    if (argc != 8 && argc != 15) {
        fprintf(stderr, "usage: shm_writer PATH HASH_HEX RATE_HZ IN_CHANNELS OUT_CHANNELS SLOTS SAMPLES "
                        "[FRAME TIME_COL ANGLE_COL SPEED_COL SPIKE_AFTER SPIKE_COL SPIKE_VALUE]\n");
        return 2;
    }
    int steady = argc == 15;
    const char *path = argv[1];
    uint8_t hash[32];
    for (int i = 0; i < 32; i++) {
        unsigned byte;
        if (sscanf(argv[2] + 2 * i, "%2x", &byte) != 1) {
            fprintf(stderr, "shm_writer: HASH_HEX must be 64 hex digits\n");
            return 2;
        }
        hash[i] = (uint8_t)byte;
    }
    double rate = atof(argv[3]);
    int64_t in_channels = atoll(argv[4]), out_channels = atoll(argv[5]), slots = atoll(argv[6]);
    int64_t samples = atoll(argv[7]);
    int64_t total = rs_shm_total_bytes(in_channels, out_channels, slots, slots);
    int fd = open(path, O_RDWR | O_CREAT | O_EXCL, 0660);
    if (fd < 0 || fchmod(fd, 0660) != 0) { /* the umask would narrow the mode */
        perror("shm_writer: create");
        return 1;
    }
    int error = posix_fallocate(fd, 0, total); /* not sparse: a full tmpfs would SIGBUS both processes later */
    if (error != 0) {
        fprintf(stderr, "shm_writer: posix_fallocate: %s\n", strerror(error));
        unlink(path);
        return 1;
    }
    void *base = mmap(NULL, (size_t)total, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    if (base == MAP_FAILED) {
        perror("shm_writer: mmap");
        return 1;
    }
    rs_shm_header *h = (rs_shm_header *)base;
    rs_shm_init_header(base, hash, rate, in_channels, out_channels, slots, slots, getpid());
    h->writer_state = RS_WRITER_STREAMING;
    double *values = calloc((size_t)in_channels, sizeof(double));
    double *command = calloc((size_t)out_channels, sizeof(double));
    double *frame = calloc((size_t)in_channels, sizeof(double));
    int64_t time_col = 0, angle_col = 0, speed_col = 0, spike_after = 0, spike_col = 0, first_read = -1;
    double spike_value = 0.0;
    tally t = {1, 0, 0, 0, -1, 0, INFINITY, -INFINITY};
    if (steady) {
        char *cursor = argv[8];
        for (int64_t j = 0; j < in_channels; j++) {
            frame[j] = strtod(cursor, &cursor);
            if (*cursor == ',')
                cursor++;
        }
        time_col = atoll(argv[9]), angle_col = atoll(argv[10]), speed_col = atoll(argv[11]);
        spike_after = atoll(argv[12]), spike_col = atoll(argv[13]), spike_value = atof(argv[14]);
        t.window = spike_after;
    }
    int64_t period = (int64_t)(1e9 / rate), start = now_ns(), written = 0, stamps[4096] = {0};
    for (int64_t i = 0; i < samples; i++) {
        int64_t due = start + i * period;
        while (now_ns() < due) {
            struct timespec pause = {0, 50000};
            nanosleep(&pause, NULL);
        }
        if (steady) {
            int64_t reader = __atomic_load_n(&h->reader_state, __ATOMIC_ACQUIRE);
            if (first_read < 0 && reader == RS_READER_RUNNING)
                first_read = i;
            if (first_read >= 0 && reader == RS_READER_LEFT)
                break;
            for (int64_t j = 0; j < in_channels; j++)
                values[j] = frame[j];
            values[time_col] = (double)i / rate;
            values[angle_col] = fmod(frame[speed_col] / 60.0 * 2.0 * M_PI * (double)i / rate, 2.0 * M_PI);
            if (first_read >= 0 && i == first_read + spike_after) {
                values[spike_col] = spike_value;
                t.spiked_at = i;
            }
        } else {
            for (int64_t j = 0; j < in_channels; j++)
                values[j] = (double)i + (double)j / 1000.0;
        }
        int64_t stamp = now_ns();
        stamps[i % 4096] = stamp;
        rs_shm_write_sample(base, i + 1, i, stamp, values);
        written++;
        take_commands(base, steady, stamps, i, out_channels, command, &t);
    }
    usleep(200000); /* the rig PC answers the last samples */
    take_commands(base, steady, stamps, -1, out_channels, command, &t);
    __atomic_store_n(&h->writer_state, RS_WRITER_ENDED, __ATOMIC_RELEASE);
    if (steady) {
        if (t.after_low > t.after_high) /* no command in the window: JSON has no inf */
            printf("{\"written\": %lld, \"spiked_at\": %lld, \"commands\": %lld, \"after_low\": null, "
                   "\"after_high\": null}\n", (long long)written, (long long)t.spiked_at, (long long)t.commands);
        else
            printf("{\"written\": %lld, \"spiked_at\": %lld, \"commands\": %lld, \"after_low\": %.17g, "
                   "\"after_high\": %.17g}\n", (long long)written, (long long)t.spiked_at, (long long)t.commands,
                   t.after_low, t.after_high);
        munmap(base, (size_t)total);
        close(fd);
        unlink(path);
        return 0;
    }
    printf("{\"written\": %lld, \"commands\": %lld, \"wrong\": %lld, \"torn\": %lld}\n", (long long)written,
           (long long)t.commands, (long long)t.wrong, (long long)t.torn);
    munmap(base, (size_t)total);
    close(fd);
    unlink(path);
    return 0;
}
