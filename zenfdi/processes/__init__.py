"""Process plumbing: the fork server, the children of an emulator run, the supervisor of a campaign
run, and the Linux bits they share.
"""
