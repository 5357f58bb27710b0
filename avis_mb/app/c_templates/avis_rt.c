/* avis_rt.c - avis-rt: the generated AVIS controller against a target over UDP, at a set rate.
 * Written by `avis export-controller` next to avis_controller.{c,h} (@SCENARIO@, @FS_HZ@ Hz).
 *
 * The controller's side of the hardware I/O protocol, version 1 (avis_mb/io/protocol.py), and the
 * rules of avis_mb.io.net_io.NetworkIO: lock-step (start -> measurement 0; command k ->
 * measurement k + 1), a command resent when its measurement does not come within --timeout-ms
 * (a counted retry), the watchdog tripping after --watchdog-ms without a fresh measurement (zero
 * outputs sent, the event printed, exit status 3), commands clipped to the output limits and the
 * clipped samples counted, every received packet checked (magic, version, length, CRC-32, type,
 * source, sequence) and the rejected ones counted by reason.
 *
 * Pacing as avis_mb.io.paced.Pacer, on CLOCK_MONOTONIC with absolute-time clock_nanosleep: sample
 * k is due at t0 + k / rate; a sample that starts more than a period late is an overrun, counted,
 * and the schedule restarts from it.  Optional SCHED_FIFO (--fifo PRIORITY), CPU pinning (--cpu N)
 * and locked memory: best effort, a warning when not permitted.  Everything is allocated before
 * the loop; the log rows are kept in memory and written at the end (also after a watchdog trip or
 * Ctrl-C): a binary file, see write_log() and avis_mb.app.export_c.read_rt_log.
 *
 * Exit status: 0 done, 2 bad options or setup, 3 watchdog trip, 4 the log could not be written,
 * 130 interrupted.  The last line on standard output is a JSON summary.
 *
 * Build: cc -O2 -std=c99 -ffp-contract=off -o avis-rt avis_rt.c avis_controller.c -lm
 */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <unistd.h>

#include "avis_controller.h"

/* ---- protocol version 1 (avis_mb/io/protocol.py) ---------------------------------------- */
#define P_VERSION 1
#define P_MEASUREMENT 1
#define P_COMMAND 2
#define P_START 3
#define P_STATS 4
#define P_HEADER 24
#define P_CRC 4
#define P_MAX 4096
#define N_MEAS 14
#define N_CMD 7

/* ---- the log file ------------------------------------------------------------------------ */
#define LOG_MAGIC "AVISRTLG"
#define LOG_VERSION 1
static const char *LOG_COLUMNS =
    "t,a_f_meas.0,a_f_meas.1,a_f_meas.2,a_f_meas.3,a_f_meas.4,a_f_meas.5,"
    "a_i_meas.0,a_i_meas.1,a_i_meas.2,a_i_meas.3,a_i_meas.4,a_i_meas.5,x_m_meas,"
    "u_base.0,u_base.1,u_base.2,u_base.3,u_base.4,u_base.5,u_stage,bad_sample,start_late,round_trip";
#define LOG_NCOLS 24

enum { R_SOURCE, R_LENGTH, R_MAGIC, R_VERSION, R_CHECKSUM, R_TYPE, R_SEQUENCE, R_N };
static const char *REASONS[R_N] = {"source", "length", "magic", "version", "checksum", "type", "sequence"};

typedef struct {
    /* options */
    const char *host, *bind_host, *log_path;
    int port, fifo, cpu, spin, pace;
    double rate, seconds, timeout_s, watchdog_s, start_timeout_s, vlim, ilim, spin_s;
    long samples, seed, bench;
    /* state */
    int sock;
    struct sockaddr_in target;
    long k;
    double last_cmd[N_CMD];
    double meas[N_MEAS];
    double sent_at;
    /* counters */
    long sent, received, retries, late, clipped, overruns, rejected[R_N];
    char fault[200];
} rt_t;

static volatile sig_atomic_t stop_requested = 0;
static void on_signal(int sig) { (void)sig; stop_requested = 1; }

static uint32_t crc_table[256];
static void crc_init(void)
{
    uint32_t c;
    int n, j;
    for (n = 0; n < 256; n++) {
        c = (uint32_t)n;
        for (j = 0; j < 8; j++) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        crc_table[n] = c;
    }
}
static uint32_t crc32_of(const unsigned char *p, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    for (i = 0; i < n; i++) c = crc_table[(c ^ p[i]) & 0xFFu] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

/* little-endian fields, whatever the host's byte order */
static void put_u16(unsigned char *p, unsigned v) { p[0] = (unsigned char)v; p[1] = (unsigned char)(v >> 8); }
static void put_u32(unsigned char *p, uint32_t v) { int i; for (i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i)); }
static void put_f64(unsigned char *p, double x)
{
    uint64_t v;
    int i;
    memcpy(&v, &x, 8);
    for (i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static unsigned get_u16(const unsigned char *p) { return (unsigned)p[0] | ((unsigned)p[1] << 8); }
static uint32_t get_u32(const unsigned char *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static double get_f64(const unsigned char *p)
{
    uint64_t v = 0;
    double x;
    int i;
    for (i = 7; i >= 0; i--) v = (v << 8) | p[i];
    memcpy(&x, &v, 8);
    return x;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void sleep_until(double t)
{
    struct timespec ts;
    ts.tv_sec = (time_t)t;
    ts.tv_nsec = (long)((t - (double)ts.tv_sec) * 1e9);
    if (ts.tv_nsec >= 1000000000L) { ts.tv_sec += 1; ts.tv_nsec -= 1000000000L; }
    if (ts.tv_nsec < 0) ts.tv_nsec = 0;
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR && !stop_requested) {}
}

static void send_packet(rt_t *rt, int kind, long seq, const double *payload, int n)
{
    unsigned char buf[P_HEADER + 8 * 16 + P_CRC];
    size_t len = (size_t)(P_HEADER + 8 * n);
    int i;
    memcpy(buf, "AVIS", 4);
    put_u16(buf + 4, P_VERSION);
    put_u16(buf + 6, (unsigned)kind);
    put_u32(buf + 8, (uint32_t)((unsigned long)seq & 0xFFFFFFFFul));
    rt->sent_at = now_s();
    put_f64(buf + 12, rt->sent_at);
    put_u16(buf + 20, (unsigned)(8 * n));
    put_u16(buf + 22, 0);
    for (i = 0; i < n; i++) put_f64(buf + P_HEADER + 8 * i, payload[i]);
    put_u32(buf + len, crc32_of(buf, len));
    if (sendto(rt->sock, buf, len + P_CRC, 0, (const struct sockaddr *)&rt->target, sizeof rt->target) >= 0)
        rt->sent++;
}

/* 1 if the datagram is the measurement of sample rt->k (then stored in rt->meas), else 0 (counted). */
static int accept_packet(rt_t *rt, const unsigned char *d, size_t n, const struct sockaddr_in *src)
{
    unsigned length, kind, expected;
    uint32_t seq;
    int i;
    if (src->sin_addr.s_addr != rt->target.sin_addr.s_addr || src->sin_port != rt->target.sin_port) {
        rt->rejected[R_SOURCE]++;
        return 0;
    }
    if (n < P_HEADER + P_CRC) { rt->rejected[R_LENGTH]++; return 0; }
    if (memcmp(d, "AVIS", 4) != 0) { rt->rejected[R_MAGIC]++; return 0; }
    if (get_u16(d + 4) != P_VERSION) { rt->rejected[R_VERSION]++; return 0; }
    length = get_u16(d + 20);
    if (n != P_HEADER + (size_t)length + P_CRC) { rt->rejected[R_LENGTH]++; return 0; }
    if (get_u32(d + n - P_CRC) != crc32_of(d, n - P_CRC)) { rt->rejected[R_CHECKSUM]++; return 0; }
    if (length % 8) { rt->rejected[R_LENGTH]++; return 0; }
    kind = get_u16(d + 6);
    if (kind < P_MEASUREMENT || kind > P_STATS) { rt->rejected[R_TYPE]++; return 0; }
    expected = kind == P_MEASUREMENT ? N_MEAS : kind == P_COMMAND ? N_CMD : kind == P_START ? 1 : length / 8;
    if (length / 8 != expected) { rt->rejected[R_LENGTH]++; return 0; }
    if (kind != P_MEASUREMENT) { rt->rejected[R_TYPE]++; return 0; }
    seq = get_u32(d + 8);
    if (seq != (uint32_t)((unsigned long)rt->k & 0xFFFFFFFFul)) {
        if ((long)seq < rt->k) rt->late++;
        rt->rejected[R_SEQUENCE]++;
        return 0;
    }
    rt->received++;
    for (i = 0; i < N_MEAS; i++) rt->meas[i] = get_f64(d + P_HEADER + 8 * i);
    return 1;
}

static const double ZERO[N_CMD] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};

static void trip(rt_t *rt, double waited)
{
    snprintf(rt->fault, sizeof rt->fault, "watchdog: no measurement of sample %ld for %.1f ms", rt->k, 1e3 * waited);
    send_packet(rt, P_COMMAND, rt->k, ZERO, N_CMD);  /* outputs to zero */
    memset(rt->last_cmd, 0, sizeof rt->last_cmd);
}

/* Wait for the measurement of sample rt->k; resend (start or the last command) every retry_s;
   0 when it came, -1 on a watchdog trip (rt->fault set), -2 when interrupted. */
static int await_measurement(rt_t *rt, int start, double deadline_s, double retry_s)
{
    unsigned char buf[P_MAX];
    struct sockaddr_in src;
    socklen_t slen;
    ssize_t n;
    double t0 = now_s(), deadline = t0 + deadline_s, next_try = t0 + retry_s, now, wait;
    double seed = (double)rt->seed;
    struct timespec ts;
    struct pollfd pfd;
    pfd.fd = rt->sock;
    pfd.events = POLLIN;
    for (;;) {
        if (stop_requested) return -2;
        now = now_s();
        if (now >= deadline) { trip(rt, now - t0); return -1; }
        if (!rt->spin) {
            wait = (next_try < deadline ? next_try : deadline) - now;
            if (wait < 1e-5) wait = 1e-5;
            ts.tv_sec = (time_t)wait;
            ts.tv_nsec = (long)((wait - (double)ts.tv_sec) * 1e9);
            if (ppoll(&pfd, 1, &ts, NULL) < 0 && errno != EINTR) return -1;
        }
        slen = sizeof src;
        n = recvfrom(rt->sock, buf, sizeof buf, MSG_DONTWAIT, (struct sockaddr *)&src, &slen);
        if (n < 0) {  /* nothing yet (or an ICMP error): resend when due */
            now = now_s();
            if (now >= next_try && now < deadline) {
                rt->retries++;
                if (start) send_packet(rt, P_START, 0, &seed, 1);
                else send_packet(rt, P_COMMAND, rt->k - 1, rt->last_cmd, N_CMD);
                next_try = now_s() + retry_s;
            }
            continue;
        }
        if (accept_packet(rt, buf, (size_t)n, &src)) return 0;
    }
}

static double clip(double x, double lim, int *hit)
{
    if (x > lim) { *hit = 1; return lim; }
    if (x < -lim) { *hit = 1; return -lim; }
    return x;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y ? 1 : 0;
}

static double percentile(const double *sorted, long n, double q)  /* numpy's default (linear) */
{
    double pos, frac;
    long i;
    if (n <= 0) return 0.0;
    pos = q / 100.0 * (double)(n - 1);
    i = (long)pos;
    frac = pos - (double)i;
    return i + 1 < n ? sorted[i] + (sorted[i + 1] - sorted[i]) * frac : sorted[n - 1];
}

static int write_log(const char *path, const double *rows, long nrows, double rate)
{
    unsigned char head[36];
    FILE *f = fopen(path, "wb");
    size_t names = strlen(LOG_COLUMNS);
    long r;
    int c;
    unsigned char cell[8];
    if (!f) return -1;
    /* header, little-endian: magic[8] "AVISRTLG", u32 version, u32 columns, f64 rate [Hz],
       u64 rows, u32 length of the column names, then the names (ASCII, comma-separated) */
    memcpy(head, LOG_MAGIC, 8);
    put_u32(head + 8, LOG_VERSION);
    put_u32(head + 12, LOG_NCOLS);
    put_f64(head + 16, rate);
    put_u32(head + 24, (uint32_t)((unsigned long)nrows & 0xFFFFFFFFul));
    put_u32(head + 28, (uint32_t)(((unsigned long long)nrows >> 32) & 0xFFFFFFFFull));
    put_u32(head + 32, (uint32_t)names);
    if (fwrite(head, 1, 36, f) != 36 || fwrite(LOG_COLUMNS, 1, names, f) != names) { fclose(f); return -1; }
    for (r = 0; r < nrows; r++)
        for (c = 0; c < LOG_NCOLS; c++) {  /* rows of float64, little-endian */
            put_f64(cell, rows[r * LOG_NCOLS + c]);
            if (fwrite(cell, 1, 8, f) != 8) { fclose(f); return -1; }
        }
    return fclose(f) == 0 ? 0 : -1;
}

static void usage(FILE *f)
{
    fprintf(f,
        "usage: avis-rt [--host H] [--port P] [--rate HZ | --no-pace] [--seconds S | --samples N] [--seed N]\n"
        "               [--log FILE] [--fifo PRIORITY] [--cpu N] [--spin] [--spin-us US] [--timeout-ms MS]\n"
        "               [--watchdog-ms MS]"
        "               [--start-timeout-s S] [--voltage-limit V] [--current-limit A] [--bind ADDR]\n"
        "       avis-rt --bench N\n"
        "The %s controller (generated for %g Hz) against a target speaking the AVIS UDP protocol v1.\n"
        "--spin busy-polls the socket; --spin-us: spin on the clock for the last US before a sample is due,\n"
        "sleeping (clock_nanosleep, absolute) until then (default 300, as avis_mb.io.paced.Pacer; with --fifo\n"
        "use a few tens: a task spinning under SCHED_FIFO all the time is throttled by the kernel).\n"
        "Defaults: 127.0.0.1:7300, --rate %g, --seconds 1, --seed 0, --timeout-ms 2, --watchdog-ms 50,\n"
        "--start-timeout-s 30, --voltage-limit 10, --current-limit 2 (as avis_mb.io.net_io.NetworkIO).\n"
        "--bench N: time N avis_step calls on synthetic measurements, print JSON, no network.\n",
        AVIS_SCENARIO, (double)AVIS_FS_HZ, (double)AVIS_FS_HZ);
}

static int bad_option(const char *opt, const char *value, const char *why)
{
    fprintf(stderr, "avis-rt: %s %s: %s\n", opt, value ? value : "(missing)", why);
    return 2;
}

static int number(const char *opt, const char *s, double lo, double hi, double *out)
{
    char *end;
    double x;
    if (!s) return bad_option(opt, s, "needs a value");
    errno = 0;
    x = strtod(s, &end);
    if (errno || end == s || *end != '\0' || !(x >= lo && x <= hi)) {
        char why[96];
        snprintf(why, sizeof why, "not a number in [%g, %g]", lo, hi);
        return bad_option(opt, s, why);
    }
    *out = x;
    return 0;
}

static int whole(const char *opt, const char *s, long lo, long hi, long *out)
{
    double x;
    int rc = number(opt, s, (double)lo, (double)hi, &x);
    if (rc) return rc;
    if (x != floor(x)) return bad_option(opt, s, "not a whole number");
    *out = (long)x;
    return 0;
}

static int parse(rt_t *rt, int argc, char **argv)
{
    int i, rc = 0;
    long v;
    int have_seconds = 0, have_samples = 0, have_rate = 0;
    for (i = 1; i < argc && rc == 0; i++) {
        const char *o = argv[i], *a = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(o, "--help") || !strcmp(o, "-h")) { usage(stdout); exit(0); }
        else if (!strcmp(o, "--host")) { if (!a) return bad_option(o, a, "needs a value"); rt->host = a; i++; }
        else if (!strcmp(o, "--bind")) { if (!a) return bad_option(o, a, "needs a value"); rt->bind_host = a; i++; }
        else if (!strcmp(o, "--port")) { rc = whole(o, a, 1, 65535, &v); rt->port = (int)v; i++; }
        else if (!strcmp(o, "--rate")) { rc = number(o, a, 1.0, 1e6, &rt->rate); have_rate = 1; i++; }
        else if (!strcmp(o, "--no-pace")) rt->pace = 0;
        else if (!strcmp(o, "--seconds")) { rc = number(o, a, 1e-6, 1e7, &rt->seconds); have_seconds = 1; i++; }
        else if (!strcmp(o, "--samples")) { rc = whole(o, a, 1, 2000000000L, &rt->samples); have_samples = 1; i++; }
        else if (!strcmp(o, "--seed")) { rc = whole(o, a, 0, 4294967295L, &rt->seed); i++; }
        else if (!strcmp(o, "--log")) { if (!a) return bad_option(o, a, "needs a file"); rt->log_path = a; i++; }
        else if (!strcmp(o, "--fifo")) { rc = whole(o, a, 1, 99, &v); rt->fifo = (int)v; i++; }
        else if (!strcmp(o, "--cpu")) { rc = whole(o, a, 0, 4095, &v); rt->cpu = (int)v; i++; }
        else if (!strcmp(o, "--spin")) rt->spin = 1;
        else if (!strcmp(o, "--spin-us")) { rc = number(o, a, 0.0, 1e6, &rt->spin_s); rt->spin_s *= 1e-6; i++; }
        else if (!strcmp(o, "--timeout-ms")) { rc = number(o, a, 0.001, 1e5, &rt->timeout_s); rt->timeout_s *= 1e-3; i++; }
        else if (!strcmp(o, "--watchdog-ms")) { rc = number(o, a, 0.001, 1e6, &rt->watchdog_s); rt->watchdog_s *= 1e-3; i++; }
        else if (!strcmp(o, "--start-timeout-s")) { rc = number(o, a, 0.001, 1e5, &rt->start_timeout_s); i++; }
        else if (!strcmp(o, "--voltage-limit")) { rc = number(o, a, 0.0, 1e6, &rt->vlim); i++; }
        else if (!strcmp(o, "--current-limit")) { rc = number(o, a, 0.0, 1e6, &rt->ilim); i++; }
        else if (!strcmp(o, "--bench")) { rc = whole(o, a, 1, 2000000000L, &rt->bench); i++; }
        else { fprintf(stderr, "avis-rt: unknown option %s (see --help)\n", o); return 2; }
    }
    if (rc) return rc;
    if (have_seconds && have_samples) {
        fprintf(stderr, "avis-rt: --seconds and --samples: give one of them\n");
        return 2;
    }
    if (have_rate && !rt->pace) {
        fprintf(stderr, "avis-rt: --rate and --no-pace: give one of them\n");
        return 2;
    }
    if (!have_samples) {
        double n = rt->seconds * rt->rate;
        if (n < 1.0 || n > 2e9) {
            fprintf(stderr, "avis-rt: --seconds %g at --rate %g is %.0f samples; 1 to 2e9 allowed\n", rt->seconds,
                    rt->rate, n);
            return 2;
        }
        rt->samples = (long)(n + 0.5);
    }
    if (rt->timeout_s > rt->watchdog_s) {
        fprintf(stderr, "avis-rt: --timeout-ms %g is longer than --watchdog-ms %g: no retry would be sent\n",
                1e3 * rt->timeout_s, 1e3 * rt->watchdog_s);
        return 2;
    }
    return 0;
}

static int bench(long n)
{
    static avis_state s;
    avis_measurement m;
    avis_command c;
    long k, b, per = n < 1000 ? n : 1000, blocks = (n + per - 1) / per, done = 0;
    double *cost = malloc((size_t)blocks * sizeof *cost), sum = 0.0;
    int i;
    if (!cost) return 2;
    avis_init(&s);
    memset(&m, 0, sizeof m);
    for (b = 0; b < blocks; b++) {
        long todo = n - done < per ? n - done : per;
        double t0 = now_s();
        for (k = done; k < done + todo; k++) {  /* synthetic: small sines on every channel */
            double t = (double)k / AVIS_FS_HZ;
            for (i = 0; i < 6; i++) {
                m.floor_acc[i] = 1e-4 * sin(2.0 * M_PI * (3.0 + i) * t);
                m.base_acc[i] = 1e-5 * cos(2.0 * M_PI * (5.0 + i) * t);
            }
            m.stage_position = 1e-3 * sin(2.0 * M_PI * t);
            m.time = t;
            m.sample = k;
            avis_step(&s, &m, &c);
            sum += c.stage_current;
        }
        cost[b] = (now_s() - t0) / (double)todo;
        done += todo;
    }
    qsort(cost, (size_t)blocks, sizeof *cost, cmp_double);
    printf("{\"scenario\": \"%s\", \"samples\": %ld, \"step_us_median\": %.4f, \"step_us_min\": %.4f, "
           "\"checksum\": %.17g}\n", AVIS_SCENARIO, n, 1e6 * percentile(cost, blocks, 50.0), 1e6 * cost[0], sum);
    free(cost);
    return 0;
}

int main(int argc, char **argv)
{
    static avis_state state;
    static rt_t rt;
    avis_measurement m;
    avis_command c;
    double *rows, *late, *starts, period, t0 = 0.0, due, now, start, j50, j99, jmax, rate_hz;
    long k, done = 0, n;
    int rc, i, status = 0, hit;
    struct sigaction sa;
    struct sockaddr_in local;

    rt.host = "127.0.0.1";
    rt.bind_host = "127.0.0.1";
    rt.port = 7300;
    rt.rate = AVIS_FS_HZ;
    rt.seconds = 1.0;
    rt.pace = 1;
    rt.fifo = 0;
    rt.cpu = -1;
    rt.timeout_s = 0.002;
    rt.watchdog_s = 0.05;
    rt.start_timeout_s = 30.0;
    rt.vlim = 10.0;
    rt.ilim = 2.0;
    rt.spin_s = 3e-4;
    rc = parse(&rt, argc, argv);
    if (rc) return rc;
    if (rt.bench) return bench(rt.bench);
    n = rt.samples;
    crc_init();

    memset(&rt.target, 0, sizeof rt.target);
    rt.target.sin_family = AF_INET;
    rt.target.sin_port = htons((uint16_t)rt.port);
    if (inet_pton(AF_INET, rt.host, &rt.target.sin_addr) != 1)
        return bad_option("--host", rt.host, "not an IPv4 address");
    memset(&local, 0, sizeof local);
    local.sin_family = AF_INET;
    if (inet_pton(AF_INET, rt.bind_host, &local.sin_addr) != 1)
        return bad_option("--bind", rt.bind_host, "not an IPv4 address");

    /* everything the loop touches, allocated now */
    rows = calloc((size_t)n * LOG_NCOLS, sizeof *rows);
    late = malloc((size_t)n * sizeof *late);
    starts = malloc((size_t)n * sizeof *starts);
    if (!rows || !late || !starts) {
        fprintf(stderr, "avis-rt: cannot allocate the log of %ld samples\n", n);
        return 2;
    }
    memset(rows, 0, (size_t)n * LOG_NCOLS * sizeof *rows);  /* touch the pages before the loop */
    memset(late, 0, (size_t)n * sizeof *late);
    memset(starts, 0, (size_t)n * sizeof *starts);

    rt.sock = socket(AF_INET, SOCK_DGRAM, 0);
    if (rt.sock < 0 || bind(rt.sock, (struct sockaddr *)&local, sizeof local) < 0) {
        fprintf(stderr, "avis-rt: cannot open a UDP socket on %s: %s\n", rt.bind_host, strerror(errno));
        return 2;
    }
    i = 1 << 22;
    setsockopt(rt.sock, SOL_SOCKET, SO_RCVBUF, &i, sizeof i);

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);

    if (rt.cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(rt.cpu, &set);
        if (sched_setaffinity(0, sizeof set, &set) != 0)
            fprintf(stderr, "avis-rt: warning: --cpu %d not applied (%s)\n", rt.cpu, strerror(errno));
    }
    if (rt.fifo > 0) {
        struct sched_param sp;
        sp.sched_priority = rt.fifo;
        if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0)
            fprintf(stderr, "avis-rt: warning: --fifo %d not applied (%s); running SCHED_OTHER\n", rt.fifo,
                    strerror(errno));
        if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
            fprintf(stderr, "avis-rt: warning: memory not locked (%s)\n", strerror(errno));
    }

    avis_init(&state);
    memset(&m, 0, sizeof m);
    memset(&c, 0, sizeof c);

    /* activate: start (with the seed), the measurement of sample 0; start resent every second */
    rt.k = 0;
    {
        double seed = (double)rt.seed;
        send_packet(&rt, P_START, 0, &seed, 1);
    }
    rc = await_measurement(&rt, 1, rt.start_timeout_s, 1.0);
    if (rc == -1) {
        fprintf(stderr, "avis-rt: no measurement of sample 0 within %g s of start from %s:%d\n",
                rt.start_timeout_s, rt.host, rt.port);
        status = 3;
    } else if (rc == -2) {
        status = 130;
    }

    period = 1.0 / rt.rate;
    for (k = 0; k < n && status == 0; k++) {
        double *row = rows + k * LOG_NCOLS, rtt;
        if (rt.pace) {  /* as avis_mb.io.paced.Pacer, on the monotonic clock */
            now = now_s();
            if (k == 0) t0 = now;
            due = t0 + (double)k * period;
            if (now > due + period) {
                rt.overruns++;
                t0 += now - due;
                due = now;
            }
            if (due - now > rt.spin_s) sleep_until(due - rt.spin_s);
            while ((start = now_s()) < due) {}
            late[k] = start - due;
        } else {
            start = now_s();
            late[k] = 0.0;
        }
        starts[k] = start;
        /* read: the measurement of sample k (sample 0 came with the start) */
        if (k > 0) {
            rc = await_measurement(&rt, 0, rt.watchdog_s, rt.timeout_s);
            if (rc == -1) { status = 3; break; }
            if (rc == -2) { status = 130; break; }
        }
        rtt = now_s() - rt.sent_at;
        for (i = 0; i < 6; i++) {
            m.floor_acc[i] = rt.meas[i];
            m.base_acc[i] = rt.meas[6 + i];
        }
        m.stage_position = rt.meas[12];
        m.time = rt.meas[13];
        m.sample = k;
        rc = avis_step(&state, &m, &c);
        /* write: the command of sample k, clipped to the limits */
        hit = 0;
        for (i = 0; i < 6; i++) rt.last_cmd[i] = clip(c.base_voltage[i], rt.vlim, &hit);
        rt.last_cmd[6] = clip(c.stage_current, rt.ilim, &hit);
        rt.clipped += hit;
        rt.k = k + 1;
        send_packet(&rt, P_COMMAND, k, rt.last_cmd, N_CMD);
        /* the row: what the controller saw and commanded (before clipping, as the run log) */
        row[0] = m.time;
        for (i = 0; i < 6; i++) row[1 + i] = m.floor_acc[i];
        for (i = 0; i < 6; i++) row[7 + i] = m.base_acc[i];
        row[13] = m.stage_position;
        for (i = 0; i < 6; i++) row[14 + i] = c.base_voltage[i];
        row[20] = c.stage_current;
        row[21] = rc ? 0.0 : 1.0;
        row[22] = late[k];
        row[23] = k > 0 ? rtt : NAN;
        done = k + 1;
    }
    if (status == 0) send_packet(&rt, P_COMMAND, rt.k, ZERO, N_CMD);  /* deactivate: outputs to zero */
    if (status == 3 && rt.fault[0]) fprintf(stderr, "avis-rt: %s; outputs set to zero\n", rt.fault);

    /* the summary (after the loop: sorting allowed) */
    rate_hz = done > 1 && starts[done - 1] > starts[0] ? (double)(done - 1) / (starts[done - 1] - starts[0]) : 0.0;
    j50 = j99 = jmax = 0.0;
    if (done > 0) {
        qsort(late, (size_t)done, sizeof *late, cmp_double);
        j50 = 1e6 * percentile(late, done, 50.0);
        j99 = 1e6 * percentile(late, done, 99.0);
        jmax = 1e6 * late[done - 1];
    }
    if (rt.log_path && write_log(rt.log_path, rows, done, rt.pace ? rt.rate : (double)AVIS_FS_HZ) != 0) {
        fprintf(stderr, "avis-rt: --log %s: cannot write the log (%s)\n", rt.log_path, strerror(errno));
        if (status == 0) status = 4;
    }
    printf("{\"scenario\": \"%s\", \"samples\": %ld, \"of\": %ld, \"rate_hz\": %.3f, \"paced\": %s, "
           "\"jitter_us\": {\"p50\": %.3f, \"p99\": %.3f, \"max\": %.3f}, \"overruns\": %ld, \"sent\": %ld, "
           "\"received\": %ld, \"retries\": %ld, \"late\": %ld, \"clipped\": %ld, \"bad_samples\": %ld, \"rejected\": {",
           AVIS_SCENARIO, done, n, rate_hz, rt.pace ? "true" : "false", j50, j99, jmax, rt.overruns, rt.sent,
           rt.received, rt.retries, rt.late, rt.clipped, avis_bad_samples(&state));
    for (i = 0; i < R_N; i++) printf("%s\"%s\": %ld", i ? ", " : "", REASONS[i], rt.rejected[i]);
    printf("}, \"adaptation\": {");
    for (i = 0; i < 2; i++) {  /* each adaptation's counters (none: null) */
        avis_adaptation_status a;
        printf("%s\"%s\": ", i ? ", " : "", i == AVIS_STAGE ? "stage" : "base");
        if (avis_adaptation(&state, i, &a))
            printf("{\"updates\": %ld, \"skipped\": %ld, \"recoveries\": %ld, \"events\": %ld, \"frozen\": %s}",
                   a.updates, a.skipped, a.recoveries, a.events, a.frozen ? "true" : "false");
        else
            printf("null");
    }
    printf("}, \"fault\": \"%s\", \"status\": %d}\n", rt.fault, status);
    close(rt.sock);
    free(rows);
    free(late);
    free(starts);
    return status;
}
