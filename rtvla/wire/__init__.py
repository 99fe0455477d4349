"""The wire: openpi's msgpack-numpy encoding, the two framings and the client transports.

A low layer (it imports only rtvla.core) so that both the `remote` policy backend and the
policy server (`rtvla.serve`) speak exactly one implementation of the protocol.
"""
