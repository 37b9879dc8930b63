"""The untrusted side: static checks, the process that runs a policy program, and the channel to it.

Imports nothing from `server` or `worker`; keep it small, it is the trusted computing base.
"""
