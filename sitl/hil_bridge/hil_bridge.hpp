// sitl/hil_bridge: `canopy-hil`, the MatekF405 image flown in QEMU in place of canopy-fw. It
// starts qemu-system-arm -M netduinoplus2 with the image (USART1 on its stdio pipes), selects
// the image's HIL mode (drivers/hil), and takes canopy-fw's place on the DroneCAN bus: for
// every RawIMU step of canopy-sim it sends the board an Aux frame (new mag / range / flow
// samples) and a Sample frame (IMU, RC sticks), waits for the board's Motors frame and
// publishes it as the step's RawCommand, so the simulator's lockstep paces the emulated board.
// At the end (SIGTERM, or the simulator silent) it asks the board for its summary (a Query
// frame) and writes it as --summary FILE with canopy-fw's keys (shutdown, tasks, network) plus
// "hil" (frames, wall time, real-time factor).
// With --camera NAME (autonomy) it plays the camera co-processor: each new frame of the
// simulator's camera slot is packed by frame_link::encode, written to a FIFO the board reads by
// ARM semihosting (QEMU -semihosting-config, -append FIFO) and announced by a Frame frame; the
// board's Network frames (its network outputs) go to --network-log (canopy-fw's first ten CSV
// columns) and, with --frames-dir, each frame sent to DIR/<capture_us>.ppm. --set NAME=VALUE
// lines go to the board's CLI before lockstep. With --console unix:PATH the board's CLI is on a
// Unix stream socket (one client: the TUI's pane, a test): each line becomes a Cli frame, the
// board's Text frames (its CLI's output, one per step) go back to the client.
// With --icount N QEMU runs -icount shift=N,sleep=off and the board is asked for deadline mode
// (hil::kRequestDeadline): its own time per step, counted in emulated instructions, delays the
// next step's start, so its `tasks` late counts are the chip's.
// Exit: 0 stopped by SIGTERM/SIGINT or the simulator ending; 1 QEMU failed (did not boot, no
// answer within the timeout, exited); 2 bad flags, or a --set the board refused.
// Host-only (POSIX).
#pragma once

namespace canopy::sitl::hil_bridge {
inline constexpr int kExitOk = 0;
inline constexpr int kExitRuntime = 1;
inline constexpr int kExitBadFlags = 2;
inline constexpr int kBootTimeoutMs = 30'000;    // banner and HIL mode line, wall time
inline constexpr int kReplyTimeoutMs = 10'000;   // one Motors frame, wall time
}  // namespace canopy::sitl::hil_bridge
