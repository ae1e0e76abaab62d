/*
 * A DAQ written in C against drivers/rotorsense_shm.h, for tests/drivers/test_shm_c_writer.py.
 *
 *   shm_writer PATH HASH_HEX RATE_HZ IN_CHANNELS OUT_CHANNELS SLOTS SAMPLES
 *
 * Creates the segment, streams SAMPLES samples in real time (value j of sample i: i + j / 1000), takes the
 * commands the rig PC writes back (it answers sample i with i + a / 100 for actuator a) and prints one JSON
 * line: samples written, commands read, commands whose values or stamps are not the expected ones.
 */
#define _GNU_SOURCE
#include <fcntl.h>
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

int main(int argc, char **argv) {
    if (argc != 8) {
        fprintf(stderr, "usage: shm_writer PATH HASH_HEX RATE_HZ IN_CHANNELS OUT_CHANNELS SLOTS SAMPLES\n");
        return 2;
    }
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
    int64_t period = (int64_t)(1e9 / rate), start = now_ns(), next_command = 1;
    int64_t commands = 0, wrong = 0, torn = 0, stamps[4096] = {0};
    for (int64_t i = 0; i < samples; i++) {
        int64_t due = start + i * period;
        while (now_ns() < due) {
            struct timespec pause = {0, 50000};
            nanosleep(&pause, NULL);
        }
        for (int64_t j = 0; j < in_channels; j++)
            values[j] = (double)i + (double)j / 1000.0;
        int64_t stamp = now_ns();
        stamps[i % 4096] = stamp;
        rs_shm_write_sample(base, i + 1, i, stamp, values);
        for (;;) {
            int64_t index, echoed;
            int status = rs_shm_read_command(base, next_command, &index, &echoed, command);
            if (status == RS_READ_NONE)
                break;
            next_command++;
            if (status != RS_READ_OK) {
                torn++;
                continue;
            }
            commands++;
            int ok = index >= 0 && index <= i && echoed == stamps[index % 4096];
            for (int64_t a = 0; a < out_channels; a++)
                ok = ok && command[a] == (double)index + (double)a / 100.0;
            wrong += !ok;
        }
    }
    usleep(200000); /* the rig PC answers the last samples */
    for (;;) {
        int64_t index, echoed;
        int status = rs_shm_read_command(base, next_command, &index, &echoed, command);
        if (status == RS_READ_NONE)
            break;
        next_command++;
        if (status == RS_READ_OK) {
            commands++;
            int ok = echoed == stamps[index % 4096];
            for (int64_t a = 0; a < out_channels; a++)
                ok = ok && command[a] == (double)index + (double)a / 100.0;
            wrong += !ok;
        } else {
            torn++;
        }
    }
    __atomic_store_n(&h->writer_state, RS_WRITER_ENDED, __ATOMIC_RELEASE);
    printf("{\"written\": %lld, \"commands\": %lld, \"wrong\": %lld, \"torn\": %lld}\n", (long long)samples,
           (long long)commands, (long long)wrong, (long long)torn);
    munmap(base, (size_t)total);
    close(fd);
    unlink(path);
    return 0;
}
