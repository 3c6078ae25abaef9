"""The transport layer: key space, wire messages, Zenoh sessions, liveliness, staleness.

keys (key expressions), messages (msgspec Structs, declared once, decoded strictly),
protocol (stream table), config + session (the one session factory and the
control publishers/subscribers), liveliness, staleness, rejections. The
contract is written down in PROTOCOL.md. Importing this package does not
import Zenoh; transport.session and transport.liveliness do.
"""
