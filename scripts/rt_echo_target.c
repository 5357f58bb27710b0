/* rt_echo_target.c - a target of the AVIS UDP protocol v1 that answers at once, for scripts/bench_rt.py.
 *
 * It keeps the lock-step rules of avis plant-server (a start answers with the measurement of sample 0,
 * the command of the expected sample k with the measurement of sample k + 1, a repeated command with
 * the same answer again) but simulates nothing: every measurement is zero but its sample time
 * k / 9000 s.  Against it a runner's rate, jitter and overruns are those of the runner and the machine
 * alone, without the plant server's Python on the other side of the socket.
 *
 *   cc -O2 -std=c99 -o rt-echo rt_echo_target.c && ./rt-echo PORT [SPIN [FS]]
 *
 * SPIN 1: poll the socket without blocking.  A datagram of another protocol version, of a payload length
 * that does not fit its type, or with a wrong checksum gets no answer.  Stops on SIGTERM or SIGINT.
 */
#define _POSIX_C_SOURCE 200809L
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

#define HEADER 24
#define MEASUREMENT 1
#define COMMAND 2
#define START 3

static volatile sig_atomic_t stop = 0;
static void on_signal(int sig) { (void)sig; stop = 1; }

static uint32_t table[256];
static uint32_t crc32_of(const unsigned char *p, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    for (i = 0; i < n; i++)
        c = table[(c ^ p[i]) & 0xFFu] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}
static void put(unsigned char *p, uint64_t v, int bytes)
{
    int i;
    for (i = 0; i < bytes; i++)
        p[i] = (unsigned char)(v >> (8 * i));
}
static uint64_t get(const unsigned char *p, int bytes)
{
    uint64_t v = 0;
    int i;
    for (i = 0; i < bytes; i++)
        v |= (uint64_t)p[i] << (8 * i);
    return v;
}

int main(int argc, char **argv)
{
    struct sockaddr_in addr, src;
    struct sigaction sa;
    unsigned char in[2048], out[HEADER + 8 * 14 + 4];
    long expected = -1, steps = 0;
    int sock, spin, i, j;
    double fs;
    if (argc < 2) {
        fprintf(stderr, "usage: %s PORT [SPIN [FS]]\n", argv[0]);
        return 2;
    }
    spin = argc > 2 && atoi(argv[2]);
    fs = argc > 3 ? atof(argv[3]) : 9000.0;
    if (!(fs > 0)) {
        fprintf(stderr, "rt-echo: FS %s is not a rate > 0 [Hz]\n", argv[3]);
        return 2;
    }
    for (i = 0; i < 256; i++) {
        uint32_t c = (uint32_t)i;
        for (j = 0; j < 8; j++)
            c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        table[i] = c;
    }
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    sock = socket(AF_INET, SOCK_DGRAM, 0);
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons((uint16_t)atoi(argv[1]));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (sock < 0 || bind(sock, (struct sockaddr *)&addr, sizeof addr) != 0) {
        perror("rt-echo: bind");
        return 1;
    }
    printf("rt-echo on udp://127.0.0.1:%s\n", argv[1]);
    fflush(stdout);
    memset(out, 0, sizeof out);
    memcpy(out, "AVIS", 4);
    put(out + 4, 1, 2);
    put(out + 6, MEASUREMENT, 2);
    put(out + 20, 8 * 14, 2);
    while (!stop) {
        socklen_t len = sizeof src;
        ssize_t n = recvfrom(sock, in, sizeof in, spin ? MSG_DONTWAIT : 0, (struct sockaddr *)&src, &len);
        unsigned kind;
        long seq;
        double t;
        if (n < HEADER + 4 || memcmp(in, "AVIS", 4) != 0 || get(in + 4, 2) != 1 ||
            (long)get(in + 20, 2) != n - HEADER - 4 || get(in + n - 4, 4) != crc32_of(in, (size_t)n - 4))
            continue;
        kind = (unsigned)get(in + 6, 2);
        if ((kind == COMMAND && n != HEADER + 8 * 7 + 4) || (kind == START && n != HEADER + 8 + 4))
            continue;
        seq = (long)get(in + 8, 4);
        if (kind == START)
            expected = 0;
        else if (kind == COMMAND && expected >= 0 && seq == expected) {
            expected++;
            steps++;
        } else if (!(kind == COMMAND && seq == expected - 1))
            continue;  /* not the expected sample nor a repeat: no answer */
        t = (double)expected / fs;
        put(out + 8, (uint64_t)expected & 0xFFFFFFFFu, 4);
        memcpy(out + HEADER + 8 * 13, &t, 8);  /* little-endian hosts (x86, ARM) */
        put(out + HEADER + 8 * 14, crc32_of(out, HEADER + 8 * 14), 4);
        sendto(sock, out, sizeof out, 0, (struct sockaddr *)&src, len);
    }
    printf("{\"steps\": %ld}\n", steps);
    return 0;
}
