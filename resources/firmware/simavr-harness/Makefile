# Build the simavr harness that runs the rig firmware with its UART on a pty (see rig_sim.c).
# Needs Debian's simavr, libsimavr-dev, libsimavrparts1 and libelf-dev.
#   make                 -> ./rig_sim
#   make OUT=/some/dir   -> /some/dir/rig_sim   (the tests and `studio rig emulate` do this)
CC ?= cc
OUT ?= .
CFLAGS ?= -O2 -g -Wall -Wextra -Wno-unused-parameter
LDLIBS = -lsimavr -lelf -lpthread -lutil

$(OUT)/rig_sim: rig_sim.c Makefile
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS) -o $@ rig_sim.c $(LDLIBS)

clean:
	rm -f $(OUT)/rig_sim
.PHONY: clean
