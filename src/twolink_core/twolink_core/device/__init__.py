"""The microcontroller's protocol, host side, without I/O: frames and schema
(:mod:`.protocol`), the link's lifecycle state machine (:mod:`.link`) and the device
loop's configuration (:mod:`.loop_setup`). May import control, model and the kernel."""
