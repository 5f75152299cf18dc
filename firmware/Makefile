# twolink firmware. Targets:
#   make host       build/host/libtwolink_fw.so (the virtual MCU loads it) and the unit tests
#   make test       run the core's unit tests on the host
#   make lpc1768    build/lpc1768/twolink.{elf,bin} with arm-none-eabi-gcc, size printed
CORE := core/tl_protocol.c core/tl_device.c
HDRS := core/tl_protocol.h core/tl_device.h
CFLAGS_COMMON := -std=c99 -Wall -Wextra -Werror -pedantic -Icore
# the board port casts the stack top into the vector table: ISO C's -pedantic forbids it
CFLAGS_PORT := -std=c99 -Wall -Wextra -Werror -Icore

.PHONY: host test lpc1768 clean
host: build/host/libtwolink_fw.so build/host/test_core

build/host/libtwolink_fw.so: $(CORE) $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(CFLAGS_COMMON) -O2 -fPIC -shared -o $@.tmp $(CORE) && mv $@.tmp $@

build/host/test_core: test/test_core.c $(CORE) $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(CFLAGS_COMMON) -O2 -fsanitize=undefined -fno-sanitize-recover -o $@ test/test_core.c $(CORE)

test: build/host/test_core
	./build/host/test_core

ARM := arm-none-eabi-
ARM_FLAGS := -mcpu=cortex-m3 -mthumb -Os -ffunction-sections -fdata-sections -ffreestanding
lpc1768: build/lpc1768/twolink.bin
	$(ARM)size build/lpc1768/twolink.elf

build/lpc1768/twolink.elf: $(CORE) $(HDRS) lpc1768/main.c lpc1768/startup.c lpc1768/lpc1768.h lpc1768/lpc1768.ld
	@mkdir -p $(@D)
	$(ARM)gcc $(CFLAGS_PORT) $(ARM_FLAGS) -Ilpc1768 -Tlpc1768/lpc1768.ld -nostartfiles \
	    --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections -o $@ \
	    lpc1768/startup.c lpc1768/main.c $(CORE)

build/lpc1768/twolink.bin: build/lpc1768/twolink.elf
	$(ARM)objcopy -O binary $< $@
	python3 lpc1768/checksum.py $@

clean:
	rm -rf build
