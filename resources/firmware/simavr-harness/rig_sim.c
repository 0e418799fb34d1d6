/*
 * rig_sim: run the rig controller firmware (an AVR ELF) in simavr, for tests and rehearsals.
 *
 *  - the MCU's UART0 is bridged to a pseudo-terminal (pty) whose path is printed on stdout as
 *    "PTY <path>"; the studio's client opens that path like a real /dev/ttyACM0;
 *  - every change of a GPIO pin of ports B, C and D is appended to the pin log as
 *    "<cycle> <port><bit> <level>" (cycle = simulated CPU cycle, 1/F_CPU s each), so tests can
 *    measure strobe periods, pulse widths and trigger edges with simulated timestamps;
 *  - the simulation is paced to the wall clock times --speed (1 = real time, the default, so
 *    host-side timeouts and the firmware's watchdog agree; 0 = as fast as possible, for timing
 *    tests that need many simulated seconds).
 *
 * The firmware's idle loop sleeps (SLEEP instruction) between interrupts; simavr then jumps to
 * the next timer event, and this harness waits on the pty for that (simulated) time, so an idle
 * emulator costs almost no CPU.
 *
 * Usage: rig_sim [-m MCU] [-f F_CPU] [-s SPEED] [-l PINLOG] [-L LINK] [-t SECONDS] firmware.elf
 *   -L LINK     also create a symlink LINK -> pty (a stable path across restarts)
 *   -t SECONDS  stop after that much simulated time (0 = run until SIGTERM/SIGINT)
 *
 * Written for this project against libsimavr 1.6 (Debian 12). Build: see Makefile.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_ioport.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_irq.h>

static volatile sig_atomic_t g_stop = 0;
static avr_t *g_avr;
static int g_master = -1;       /* pty master: bytes to/from the client */
static int g_slave_keep = -1;   /* our own slave fd: keeps the pty alive when the client closes */
static int g_xon = 0;           /* simavr's UART input fifo can take a byte */
static FILE *g_pinlog;
static double g_speed = 1.0;
static struct timespec g_t0;
static uint8_t g_level[3];      /* last logged level of ports B, C, D */
static uint8_t g_known[3];      /* bit set once a pin's level was logged */
static uint8_t g_outbuf[4096];  /* bytes from the MCU waiting to be written to the pty */
static size_t g_outlen;
static unsigned long long g_dropped_out;

static void on_signal(int sig) { (void)sig; g_stop = 1; }

static double wall_elapsed(void)
{
	struct timespec now;
	clock_gettime(CLOCK_MONOTONIC, &now);
	return (now.tv_sec - g_t0.tv_sec) + (now.tv_nsec - g_t0.tv_nsec) * 1e-9;
}

static double sim_seconds(avr_cycle_count_t cycle) { return (double)cycle / g_avr->frequency; }

static void flush_out(void)
{
	while (g_outlen) {
		ssize_t n = write(g_master, g_outbuf, g_outlen);
		if (n <= 0)
			return; /* pty full (client not reading): keep the bytes for later */
		memmove(g_outbuf, g_outbuf + n, g_outlen - n);
		g_outlen -= n;
	}
}

/* UART0 output: one byte from the MCU. */
static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	if (g_outlen == sizeof(g_outbuf)) {
		g_dropped_out++; /* a client that never reads; reported at exit */
		return;
	}
	g_outbuf[g_outlen++] = (uint8_t)value;
	if (g_outlen > 256)
		flush_out();
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)value; (void)param;
	g_xon = 1;
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)value; (void)param;
	g_xon = 0;
}

/* A pin of port B/C/D changed (param = port index * 8 + bit). */
static void pin_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	if (!g_pinlog)
		return;
	int port = (int)(intptr_t)param >> 3, bit = (int)(intptr_t)param & 7;
	uint8_t mask = 1u << bit, level = value ? mask : 0;
	if ((g_known[port] & mask) && (g_level[port] & mask) == level)
		return; /* same level re-asserted: not an edge */
	g_known[port] |= mask;
	g_level[port] = (g_level[port] & ~mask) | level;
	fprintf(g_pinlog, "%llu %c%d %d\n", (unsigned long long)g_avr->cycle, "BCD"[port], bit,
		value ? 1 : 0);
}

/* Move bytes from the pty into the MCU's UART (while its fifo has room), and MCU output out. */
static void service_io(int timeout_ms)
{
	struct pollfd pfd = { .fd = g_master, .events = POLLIN | (g_outlen ? POLLOUT : 0) };
	if (!g_xon)
		pfd.events &= ~POLLIN;
	if (poll(&pfd, 1, timeout_ms) > 0) {
		if (pfd.revents & POLLOUT)
			flush_out();
		if ((pfd.revents & POLLIN) && g_xon) {
			uint8_t b;
			/* One byte at a time: simavr's UART paces bytes at the configured baud rate and
			 * signals XOFF when its input fifo is full. */
			for (int i = 0; i < 16 && g_xon; i++) {
				ssize_t n = read(g_master, &b, 1);
				if (n != 1)
					break;
				avr_raise_irq(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT), b);
			}
		}
	}
	flush_out();
}

/* Sleep callback (the MCU executed SLEEP): wait, on the pty, until the wall clock reaches the
 * simulated time at the end of the sleep, so the emulator runs at --speed and idles cheaply. */
static void sleep_hook(avr_t *avr, avr_cycle_count_t how_long)
{
	if (g_speed <= 0) {
		service_io(0);
		return;
	}
	double target = sim_seconds(avr->cycle + how_long) / g_speed;
	for (;;) {
		double ahead = target - wall_elapsed();
		if (ahead <= 0 || g_stop) {
			service_io(0);
			return;
		}
		int ms = (int)(ahead * 1000.0);
		if (ms == 0) {
			struct timespec ts = { 0, (long)(ahead * 1e9) };
			nanosleep(&ts, NULL);
			continue;
		}
		service_io(ms);
	}
}

static int open_pty(const char *link)
{
	char name[256];
	if (openpty(&g_master, &g_slave_keep, name, NULL, NULL) < 0) {
		perror("rig_sim: openpty");
		return -1;
	}
	struct termios t;
	tcgetattr(g_slave_keep, &t);
	cfmakeraw(&t);
	tcsetattr(g_slave_keep, TCSANOW, &t);
	fcntl(g_master, F_SETFL, fcntl(g_master, F_GETFL) | O_NONBLOCK);
	if (link) {
		unlink(link);
		if (symlink(name, link) < 0) {
			perror("rig_sim: symlink");
			return -1;
		}
	}
	printf("PTY %s\n", name);
	fflush(stdout);
	return 0;
}

int main(int argc, char **argv)
{
	const char *mcu = "atmega328p", *pinlog = NULL, *link = NULL;
	unsigned long f_cpu = 16000000UL;
	double stop_after = 0;
	int opt;
	while ((opt = getopt(argc, argv, "m:f:s:l:L:t:h")) != -1) {
		switch (opt) {
		case 'm': mcu = optarg; break;
		case 'f': f_cpu = strtoul(optarg, NULL, 10); break;
		case 's': g_speed = atof(optarg); break;
		case 'l': pinlog = optarg; break;
		case 'L': link = optarg; break;
		case 't': stop_after = atof(optarg); break;
		default:
			fprintf(stderr, "usage: %s [-m MCU] [-f F_CPU] [-s SPEED] [-l PINLOG] [-L LINK] "
				"[-t SECONDS] firmware.elf\n", argv[0]);
			return opt == 'h' ? 0 : 2;
		}
	}
	if (optind != argc - 1) {
		fprintf(stderr, "rig_sim: expected one firmware ELF (see -h)\n");
		return 2;
	}
	/* Die with the process that started us: a test that crashes leaves no emulator spinning. */
	prctl(PR_SET_PDEATHSIG, SIGTERM);
	signal(SIGTERM, on_signal);
	signal(SIGINT, on_signal);
	signal(SIGPIPE, SIG_IGN);

	elf_firmware_t fw;
	memset(&fw, 0, sizeof(fw));
	if (elf_read_firmware(argv[optind], &fw) != 0) {
		fprintf(stderr, "rig_sim: cannot read firmware %s\n", argv[optind]);
		return 1;
	}
	g_avr = avr_make_mcu_by_name(mcu);
	if (!g_avr) {
		fprintf(stderr, "rig_sim: unknown MCU %s\n", mcu);
		return 1;
	}
	avr_init(g_avr);
	fw.frequency = f_cpu;
	avr_load_firmware(g_avr, &fw);
	g_avr->frequency = f_cpu;
	g_avr->sleep = sleep_hook;
	g_avr->log = 0; /* simavr's own chatter off */

	if (pinlog) {
		g_pinlog = fopen(pinlog, "w");
		if (!g_pinlog) {
			perror("rig_sim: pin log");
			return 1;
		}
		setvbuf(g_pinlog, NULL, _IOLBF, 0);
		fprintf(g_pinlog, "# rig_sim pinlog mcu=%s f_cpu=%lu\n", mcu, f_cpu);
	}
	for (int port = 0; port < 3; port++)
		for (int bit = 0; bit < 8; bit++)
			avr_irq_register_notify(
				avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ("BCD"[port]), IOPORT_IRQ_PIN0 + bit),
				pin_hook, (void *)(intptr_t)(port * 8 + bit));

	avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
				uart_out_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
				uart_xon_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
				uart_xoff_hook, NULL);
	/* simavr's UART by default stops the core until a byte arrives when the firmware polls
	 * an empty receiver ("stdio" behaviour); a real UART does not. */
	uint32_t f = 0;
	avr_ioctl(g_avr, AVR_IOCTL_UART_GET_FLAGS('0'), &f);
	f &= ~(AVR_UART_FLAG_POOL_SLEEP | AVR_UART_FLAG_STDIO);
	avr_ioctl(g_avr, AVR_IOCTL_UART_SET_FLAGS('0'), &f);

	if (open_pty(link) < 0)
		return 1;
	clock_gettime(CLOCK_MONOTONIC, &g_t0);

	int state = cpu_Running;
	unsigned long iter = 0;
	while (!g_stop && state != cpu_Done && state != cpu_Crashed) {
		state = avr_run(g_avr);
		if ((++iter & 0x3ff) == 0) {
			service_io(0);
			if (g_speed > 0) { /* running (not sleeping) faster than the wall clock: wait */
				double ahead = sim_seconds(g_avr->cycle) / g_speed - wall_elapsed();
				if (ahead > 0.002) {
					struct timespec ts = { 0, (long)(ahead * 1e9) };
					nanosleep(&ts, NULL);
				}
			}
			if (stop_after > 0 && sim_seconds(g_avr->cycle) >= stop_after)
				break;
		}
	}
	flush_out();
	if (g_pinlog) {
		fprintf(g_pinlog, "# end cycle=%llu state=%d\n", (unsigned long long)g_avr->cycle, state);
		fclose(g_pinlog);
	}
	if (link)
		unlink(link);
	if (g_dropped_out)
		fprintf(stderr, "rig_sim: %llu output bytes dropped (client not reading)\n", g_dropped_out);
	if (state == cpu_Crashed) {
		fprintf(stderr, "rig_sim: the MCU crashed at cycle %llu\n", (unsigned long long)g_avr->cycle);
		return 3;
	}
	return 0;
}
