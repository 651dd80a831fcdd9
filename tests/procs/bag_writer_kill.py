"""Write a bag the way the recorder does (BagWriter, chunk flushed every period) until killed.

Each message is a String holding its index; after each flush the count so far is printed, so a
test that SIGKILLs this process knows how many messages must be readable afterwards."""
import sys
import time

from std_msgs.msg import String

from sm_msgs_py import bag, topics


def main() -> None:
    path, period = sys.argv[1], float(sys.argv[2])
    w = bag.BagWriter(path, chunk_size=64 * 1024)
    w.add_topic("/test/index", "std_msgs/msg/String", topics.STREAM_QOS)
    i, last = 0, time.monotonic()
    while True:
        w.write("/test/index", String(data=f"{i:08d}" + "x" * 200), time.time_ns())
        i += 1
        if time.monotonic() - last >= period:
            w.flush()
            last = time.monotonic()
            print(f"flushed {i}", flush=True)
        if i % 50 == 0:
            time.sleep(0.001)


if __name__ == "__main__":
    main()
