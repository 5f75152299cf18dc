# twolink firmware. Targets:
#   make host       build/host/libtwolink_fw.so (the virtual MCU loads it) and the unit tests
#   make test       run the core's unit tests on the host
#   make lpc1768    build/lpc1768/twolink.{elf,bin} with arm-none-eabi-gcc, size printed
#   make qemu-test  the core's unit tests cross-compiled for the Cortex-M3 (mps2-an385) and
#                   run in qemu-system-arm (semihosting: output and exit status)
#   make qemu       those and build/mps2_an385/control_vectors.elf
#   make mps2       build/mps2_an385/twolink.elf: the firmware for QEMU's mps2-an385 in the
#                   node graph (twolink up --hardware qemu), size printed
CORE := core/tl_protocol.c core/tl_device.c core/tl_control.c
HDRS := core/tl_protocol.h core/tl_device.h core/tl_control.h
# The control law must give the Python kernel's doubles bit for bit: no contraction of
# a*b+c into a fused multiply-add, no fast-math (tl_control.h)
FP_FLAGS := -ffp-contract=off -fno-fast-math
CFLAGS_COMMON := -std=c99 -Wall -Wextra -Werror -pedantic -Icore $(FP_FLAGS)
# the board port casts the stack top into the vector table: ISO C's -pedantic forbids it
CFLAGS_PORT := -std=c99 -Wall -Wextra -Werror -Icore $(FP_FLAGS)

.PHONY: host test lpc1768 mps2 qemu qemu-test clean
host: build/host/libtwolink_fw.so build/host/test_core build/host/control_vectors

build/host/libtwolink_fw.so: $(CORE) $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(CFLAGS_COMMON) -O2 -fPIC -shared -o $@.tmp $(CORE) -lm && mv $@.tmp $@

build/host/test_core: test/test_core.c $(CORE) $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(CFLAGS_COMMON) -O2 -fsanitize=undefined -fno-sanitize-recover -o $@ test/test_core.c $(CORE) -lm

build/host/control_vectors: test/control_vectors.c $(CORE) $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(CFLAGS_COMMON) -O2 -o $@ test/control_vectors.c $(CORE) -lm

test: build/host/test_core
	./build/host/test_core

ARM := arm-none-eabi-
# -O2, the flags the cycle budget is counted with (test/device_tick.c): -Os saves 1 KB of
# the 512 KB of flash and costs the device loop's tick about 1,900 instructions
ARM_OPT := -mcpu=cortex-m3 -mthumb -O2
ARM_FLAGS := $(ARM_OPT) -ffunction-sections -fdata-sections -ffreestanding
lpc1768: build/lpc1768/twolink.bin
	$(ARM)size build/lpc1768/twolink.elf

build/lpc1768/twolink.elf: $(CORE) $(HDRS) lpc1768/main.c lpc1768/startup.c lpc1768/lpc1768.h lpc1768/lpc1768.ld
	@mkdir -p $(@D)
	$(ARM)gcc $(CFLAGS_PORT) $(ARM_FLAGS) -Ilpc1768 -Tlpc1768/lpc1768.ld -nostartfiles \
	    --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections -o $@ \
	    lpc1768/startup.c lpc1768/main.c $(CORE) -lm

build/lpc1768/twolink.bin: build/lpc1768/twolink.elf
	$(ARM)objcopy -O binary $< $@
	python3 lpc1768/checksum.py $@

# Semihosted programs for QEMU's mps2-an385 (Cortex-M3, soft-float, newlib's libm)
QEMU_FLAGS := $(ARM_OPT) --specs=rdimon.specs -Tmps2_an385/semihost.ld
build/mps2_an385/%.elf: test/%.c $(CORE) $(HDRS) mps2_an385/vectors.c mps2_an385/semihost.ld
	@mkdir -p $(@D)
	$(ARM)gcc $(CFLAGS_PORT) $(QEMU_FLAGS) -o $@ mps2_an385/vectors.c $< $(CORE) -lm

# The graph port for mps2-an385 (main.c: the tick and the host protocol through a mailbox
# in PSRAM that the plant's process maps, a doorbell on UART1)
mps2: build/mps2_an385/twolink.elf
	$(ARM)size $<

build/mps2_an385/twolink.elf: $(CORE) $(HDRS) mps2_an385/main.c mps2_an385/startup.c mps2_an385/board.ld
	@mkdir -p $(@D)
	$(ARM)gcc $(CFLAGS_PORT) $(ARM_FLAGS) -Tmps2_an385/board.ld -nostartfiles \
	    --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections -o $@ \
	    mps2_an385/startup.c mps2_an385/main.c $(CORE) -lm

qemu: build/mps2_an385/test_core.elf build/mps2_an385/control_vectors.elf \
      build/mps2_an385/device_tick.elf

qemu-test: build/mps2_an385/test_core.elf
	mps2_an385/run.sh build/mps2_an385/test_core.elf

clean:
	rm -rf build
