"""``CountingRelay`` carries bytes both ways between a client and a loopback server and counts
them exactly."""

import socket
import threading

from navpatch.bench_relay import CountingRelay


def test_relay_carries_and_counts_both_ways():
    server = socket.create_server(("127.0.0.1", 0))

    def echo_twice() -> None:
        conn, _ = server.accept()
        with conn:
            got = b""
            while len(got) < 1000:
                got += conn.recv(4096)
            conn.sendall(got * 2)

    thread = threading.Thread(target=echo_twice, daemon=True)
    thread.start()
    relay = CountingRelay(server.getsockname()[1])
    try:
        with socket.create_connection(("127.0.0.1", relay.port)) as client:
            client.sendall(b"x" * 1000)
            back = b""
            while len(back) < 2000:
                back += client.recv(4096)
        thread.join(5)
        assert back == b"x" * 2000
        assert relay.counts() == (1000, 2000)
    finally:
        relay.close()
        server.close()
