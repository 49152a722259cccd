/*
 * replay: a minimal driver program for the Fissure runtime's UDP haptic bridge (protocol
 * version 1, documented in src/haptics/udp.rs and docs/haptics.md).
 *
 * It replays a pose trajectory (CSV: t,x,y,z or t,x,y,z,qw,qx,qy,qz; metres, seconds) at a
 * fixed rate in real time, as a haptic device's driver would send the device's pose, and logs
 * every force the runtime sends back. A real driver replaces the trajectory with the device's
 * pose (OpenHaptics hdGetDoublev(HD_CURRENT_TRANSFORM), Force Dimension dhdGetPosition, CHAI3D
 * getPosition) and sends the force it receives to the device (hdSetDoublev(HD_CURRENT_FORCE),
 * dhdSetForce, setForce), in the scene's frame and units.
 *
 *   cc -O2 -o replay replay.c -lm
 *   ./replay 127.0.0.1 PORT trajectory.csv forces.csv [rate_hz]
 *
 * forces.csv: client_time_s,pose_seq,x_m,y_m,z_m,fx_n,fy_n,fz_n,round_trip_us
 * Exit status 0 when at least one force came back.
 */
#define _POSIX_C_SOURCE 200809L
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define POSE_LEN 80
#define FORCE_LEN 80
#define MAX_KEYS 200000

typedef struct {
    double t, p[3], q[4];
} Key;

static Key keys[MAX_KEYS];
static int nkeys;

/* Little-endian encoding, whatever the host's byte order. */
static void put_u16(uint8_t *b, uint16_t v) { b[0] = v & 0xff; b[1] = v >> 8; }
static void put_u32(uint8_t *b, uint32_t v) { for (int i = 0; i < 4; i++) b[i] = (v >> (8 * i)) & 0xff; }
static void put_u64(uint8_t *b, uint64_t v) { for (int i = 0; i < 8; i++) b[i] = (v >> (8 * i)) & 0xff; }
static void put_f64(uint8_t *b, double d) { uint64_t v; memcpy(&v, &d, 8); put_u64(b, v); }
static uint32_t get_u32(const uint8_t *b) { uint32_t v = 0; for (int i = 0; i < 4; i++) v |= (uint32_t)b[i] << (8 * i); return v; }
static uint64_t get_u64(const uint8_t *b) { uint64_t v = 0; for (int i = 0; i < 8; i++) v |= (uint64_t)b[i] << (8 * i); return v; }
static double get_f64(const uint8_t *b) { uint64_t v = get_u64(b); double d; memcpy(&d, &v, 8); return d; }

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int read_trajectory(const char *path) {
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "%s: cannot open: %s\n", path, strerror(errno));
        return -1;
    }
    char line[1024];
    int lineno = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        char *hash = strchr(line, '#');
        if (hash) *hash = 0;
        double v[8];
        int n = sscanf(line, " %lf , %lf , %lf , %lf , %lf , %lf , %lf , %lf", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5], &v[6], &v[7]);
        if (n <= 0) continue; /* blank, comment or header */
        if (n != 4 && n != 8) {
            fprintf(stderr, "%s: line %d: expected 4 or 8 numbers, found %d\n", path, lineno, n);
            fclose(f);
            return -1;
        }
        if (nkeys == MAX_KEYS) break;
        Key *k = &keys[nkeys++];
        k->t = v[0];
        memcpy(k->p, &v[1], sizeof k->p);
        if (n == 8) memcpy(k->q, &v[4], sizeof k->q);
        else { k->q[0] = 1; k->q[1] = k->q[2] = k->q[3] = 0; }
    }
    fclose(f);
    if (nkeys == 0) {
        fprintf(stderr, "%s: no pose lines\n", path);
        return -1;
    }
    return 0;
}

/* Position interpolated linearly; orientation of the keyframe before (enough for a replay). */
static void pose_at(double t, double p[3], double q[4]) {
    int i = 0;
    while (i + 1 < nkeys && keys[i + 1].t <= t) i++;
    const Key *a = &keys[i], *b = &keys[i + 1 < nkeys ? i + 1 : i];
    double s = (b->t > a->t) ? (t - a->t) / (b->t - a->t) : 0.0;
    if (s < 0) s = 0;
    if (s > 1) s = 1;
    for (int k = 0; k < 3; k++) p[k] = a->p[k] + s * (b->p[k] - a->p[k]);
    memcpy(q, a->q, 4 * sizeof(double));
}

static void encode_pose(uint8_t *b, uint16_t flags, uint32_t seq, uint64_t client_us, const double p[3], const double q[4]) {
    memset(b, 0, POSE_LEN);
    memcpy(b, "FSHP", 4);
    put_u16(b + 4, 1);
    put_u16(b + 6, flags);
    put_u32(b + 8, seq);
    put_u64(b + 16, client_us);
    for (int k = 0; k < 3; k++) put_f64(b + 24 + 8 * k, p[k]);
    for (int k = 0; k < 4; k++) put_f64(b + 48 + 8 * k, q[k]);
}

int main(int argc, char **argv) {
    if (argc < 5) {
        fprintf(stderr, "usage: %s HOST PORT TRAJECTORY.csv OUT.csv [RATE_HZ]\n", argv[0]);
        return 2;
    }
    double rate = argc > 5 ? atof(argv[5]) : 1000.0;
    if (!(rate > 0)) {
        fprintf(stderr, "rate: expected a rate > 0 Hz, got %s\n", argv[5]);
        return 2;
    }
    if (read_trajectory(argv[3]) != 0) return 2;
    int fd = socket(AF_INET, SOCK_DGRAM, 0);
    if (fd < 0) { perror("socket"); return 2; }
    fcntl(fd, F_SETFL, O_NONBLOCK);
    struct sockaddr_in to = {0};
    to.sin_family = AF_INET;
    to.sin_port = htons((uint16_t)atoi(argv[2]));
    if (inet_pton(AF_INET, argv[1], &to.sin_addr) != 1) {
        fprintf(stderr, "%s: expected an IPv4 address\n", argv[1]);
        return 2;
    }
    FILE *out = fopen(argv[4], "w");
    if (!out) { fprintf(stderr, "%s: cannot write: %s\n", argv[4], strerror(errno)); return 2; }
    fprintf(out, "client_time_s,pose_seq,x_m,y_m,z_m,fx_n,fy_n,fz_n,round_trip_us\n");
    const double period = 1.0 / rate, duration = keys[nkeys - 1].t - keys[0].t;
    const double start = now_s();
    uint32_t seq = 0;
    long forces = 0;
    double fmax = 0, p[3], q[4];
    for (long n = 0;; n++) {
        double t = n * period;
        if (t > duration) break;
        /* Sleep until this tick. */
        double wait = start + t - now_s();
        if (wait > 0) {
            struct timespec ts = {(time_t)wait, (long)((wait - (time_t)wait) * 1e9)};
            nanosleep(&ts, NULL);
        }
        pose_at(keys[0].t + t, p, q);
        uint8_t b[POSE_LEN];
        uint64_t client_us = (uint64_t)((now_s() - start) * 1e6);
        encode_pose(b, 0, ++seq, client_us, p, q);
        sendto(fd, b, POSE_LEN, 0, (struct sockaddr *)&to, sizeof to);
        /* Every force that came back since the last tick. */
        uint8_t r[256];
        ssize_t len;
        while ((len = recv(fd, r, sizeof r, 0)) > 0) {
            if (len != FORCE_LEN || memcmp(r, "FSHF", 4) != 0) continue;
            double f[3] = {get_f64(r + 32), get_f64(r + 40), get_f64(r + 48)};
            uint64_t echoed = get_u64(r + 16), back = (uint64_t)((now_s() - start) * 1e6);
            double mag = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
            if (mag > fmax) fmax = mag;
            forces++;
            fprintf(out, "%.6f,%u,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%llu\n", back * 1e-6, get_u32(r + 12), p[0], p[1], p[2], f[0], f[1], f[2],
                    (unsigned long long)(back - echoed));
        }
    }
    /* Leaving: the runtime then serves the next client. */
    uint8_t b[POSE_LEN];
    encode_pose(b, 1, ++seq, (uint64_t)((now_s() - start) * 1e6), p, q);
    sendto(fd, b, POSE_LEN, 0, (struct sockaddr *)&to, sizeof to);
    fclose(out);
    close(fd);
    printf("replay: sent %u poses, received %ld forces, largest %.6g N\n", seq, forces, fmax);
    return forces > 0 ? 0 : 1;
}
