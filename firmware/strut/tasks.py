# The board's tasks on a real board: one supervised asyncio task per concern (link, IMU and
# odometry, telemetry, watchdog), each a loop around a Board method (app.py). Apart from app.py
# so that a board compiling from source parses the two in turn, not at once.

from time import ticks_diff, ticks_ms, ticks_us


async def run(board, wdt=None, imu_rate_hz=200, max_failures=10):
    """The board's tasks, joined and supervised: a task that raises stops the motors, is
    reported, and starts again; after `max_failures` in a row of one task, run() gives up
    (main.py then resets the board)."""
    import asyncio

    async def link_task():
        while True:
            board.poll(ticks_ms())
            await asyncio.sleep_ms(2)

    async def imu_task():
        period_ms = 1000 // imu_rate_hz
        last = ticks_us()
        while True:
            await asyncio.sleep_ms(period_ms)
            now = ticks_us()
            dt = ticks_diff(now, last)
            last = now
            if board.imu is not None:
                try:
                    board.imu_step(dt)
                except OSError as e:  # off the bus, or asleep after a brown-out: wake it
                    board.imu_failed(e)
                    while not board.imu_recover():
                        board.check_deadline(ticks_ms())
                        await asyncio.sleep_ms(500)
                    last = ticks_us()
                board.check_deadline(ticks_ms())  # a transfer may have blocked: the stop first

    async def telemetry_task():
        while True:
            if board.telemetry_hz:
                board.telemetry(ticks_ms())
                board.check_deadline(ticks_ms())
                await asyncio.sleep_ms(board.telemetry_period_ms())
            else:
                await asyncio.sleep_ms(100)

    async def watchdog_task():
        while True:
            if wdt is not None:
                wdt.feed()
            await asyncio.sleep_ms(100)

    async def supervised(index, body):
        failures = 0
        while True:
            started = ticks_ms()
            try:
                await body()
            except Exception as e:  # noqa: BLE001 - any failure: motors off, report, restart
                board.task_failed(index, e)
                failures = failures + 1 if ticks_diff(ticks_ms(), started) < 5000 else 1
                if failures >= max_failures:
                    board.gave_up = index  # main resets the board and tells the next host
                    raise
                await asyncio.sleep_ms(100)

    try:
        await asyncio.gather(
            supervised(0, link_task),
            supervised(1, imu_task),
            supervised(2, telemetry_task),
            supervised(3, watchdog_task),
        )
    finally:
        board.stop()
