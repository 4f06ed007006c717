# khepera-server: the robot command server of docs/robot-protocol.md.
#
#   make               cross-compile for the Khepera IV with K-Team's toolchain and libkhepera
#   make host          build for this PC against the libkhepera shim (shim/), for the twin
#   make cross         compile for the robot's ARM (Cortex-A8, ARMv7-A, soft-float ABI as K-Team's
#                      arm-angstrom-linux-gnueabi) with Debian's cross compiler
#                      (apt-get install gcc-arm-linux-gnueabi), against the shim's prototypes
#   make clean
#
# Cross-compiling needs K-Team's light toolchain and libkhepera (see README.md). Override the
# paths on the command line, e.g.
#   make KTEAM_SDK=/usr/local/khepera4-yocto LIBKHEPERA=$HOME/libkhepera-2.1
KTEAM_SDK ?= /usr/local/khepera4-yocto
CROSS_COMPILE ?= arm-angstrom-linux-gnueabi-
TOOLCHAIN_BIN ?= $(KTEAM_SDK)/build/tmp/sysroots/i686-linux/usr/bin/armv7a-vfp-neon-angstrom-linux-gnueabi
LIBKHEPERA ?= $(KTEAM_SDK)/development/libkhepera-2.1
LIBKHEPERA_BUILD ?= $(LIBKHEPERA)/build-khepera-3.5.7-custom
CROSS_CC ?= $(if $(wildcard $(TOOLCHAIN_BIN)),$(TOOLCHAIN_BIN)/,)$(CROSS_COMPILE)gcc

HOST_CC ?= cc
DEBIAN_CROSS_CC ?= arm-linux-gnueabi-gcc
ARM_FLAGS ?= -march=armv7-a -mtune=cortex-a8 -mfpu=neon -mfloat-abi=softfp
WARNINGS = -Wall -Wextra -Wshadow -Wformat=2
CFLAGS ?= -O2
BUILD = build

.PHONY: robot host cross clean
robot: $(BUILD)/robot/khepera-server
host: $(BUILD)/host/khepera-server
cross: $(BUILD)/cross/khepera_server.o $(BUILD)/cross/khepera-server

$(BUILD)/robot/khepera-server: khepera_server.c
	@mkdir -p $(dir $@)
	$(CROSS_CC) $(CFLAGS) $(WARNINGS) -std=c99 -I$(LIBKHEPERA_BUILD)/include -o $@ $< \
		-L$(LIBKHEPERA_BUILD)/lib -lkhepera -lpthread -lm

$(BUILD)/host/khepera-server: khepera_server.c shim/kh4_shim.c shim/khepera/khepera.h
	@mkdir -p $(dir $@)
	$(HOST_CC) $(CFLAGS) $(WARNINGS) -Werror -std=c99 -D_DEFAULT_SOURCE -Ishim -o $@ \
		khepera_server.c shim/kh4_shim.c

# The server alone (what links against K-Team's libkhepera on the robot), then linked with the
# shim: an ARM executable of the same code (the wheels through KH4_SHIM, or ideal).
$(BUILD)/cross/khepera_server.o: khepera_server.c shim/khepera/khepera.h
	@mkdir -p $(dir $@)
	$(DEBIAN_CROSS_CC) $(CFLAGS) $(ARM_FLAGS) $(WARNINGS) -Werror -std=c99 -D_DEFAULT_SOURCE -Ishim \
		-c -o $@ khepera_server.c

$(BUILD)/cross/khepera-server: khepera_server.c shim/kh4_shim.c shim/khepera/khepera.h
	@mkdir -p $(dir $@)
	$(DEBIAN_CROSS_CC) $(CFLAGS) $(ARM_FLAGS) $(WARNINGS) -Werror -std=c99 -D_DEFAULT_SOURCE -Ishim \
		-o $@ khepera_server.c shim/kh4_shim.c

clean:
	rm -rf $(BUILD)
