"""Drive fly0-chaos with the PyPI `toxiproxy-python` client (a client nobody here
wrote). Usage: toxiproxy_client.py HOST PORT UPSTREAM setup|teardown.

setup: create proxy "py" and a 200 ms downstream latency toxic, print the listen
address. teardown: read the toxics back, exercise version/disable/enable/reset,
destroy the proxy. Every step asserts what the client saw; exit status 0 is success.
"""
import json
import sys

from toxiproxy import Toxiproxy
from toxiproxy.exceptions import NotFound, ProxyExists

host, port, upstream, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
server = Toxiproxy()
server.update_api_consumer(host, port)
assert server.running(), "API not reachable"

if mode == "setup":
    proxy = server.create(upstream=upstream, name="py", listen="127.0.0.1:0")
    assert proxy.name == "py" and proxy.upstream == upstream, vars(proxy)
    assert not proxy.listen.endswith(":0"), proxy.listen
    try:
        server.create(upstream=upstream, name="py")
        raise AssertionError("duplicate proxy accepted")
    except ProxyExists:
        pass
    proxy.add_toxic(type="latency", attributes={"latency": 200, "jitter": 0})
    print(json.dumps({"listen": proxy.listen}))
elif mode == "teardown":
    proxy = server.get_proxy("py")
    assert proxy is not None, server.proxies()
    toxic = proxy.get_toxic("latency_downstream")
    assert toxic is not None, proxy.toxics()
    assert toxic.type == "latency" and toxic.stream == "downstream", vars(toxic)
    assert toxic.attributes["latency"] == 200, toxic.attributes
    assert toxic.toxicity == 1.0
    version = server.version()
    assert version and version.startswith(b"fly0-chaos"), version
    proxy.disable()
    assert server.get_proxy("py").enabled is False
    proxy.enable()
    assert server.get_proxy("py").enabled is True
    proxy.destroy_toxic("latency_downstream")
    assert proxy.toxics() == {}
    proxy.add_toxic(type="bandwidth", stream="upstream", attributes={"rate": 100})
    assert server.reset()
    assert server.get_proxy("py").toxics() == {}
    populated = server.populate([{"name": "py2", "upstream": upstream, "listen": "127.0.0.1:0"}])
    assert [p.name for p in populated] == ["py2"], populated
    assert proxy.destroy()
    server.destroy_all()
    assert server.proxies() == {}
    try:
        proxy.get_toxic("x")
        raise AssertionError("toxics of a deleted proxy")
    except NotFound:
        pass
    print(json.dumps({"ok": True}))
else:
    raise SystemExit("mode must be setup or teardown")
