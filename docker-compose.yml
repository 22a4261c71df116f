# docker-compose for scenario 'paper-simulation': made by
#   zenfdi compose configs/paper-simulation.yaml --run-id paper-simulation
# One Zenoh router, the plant, the orchestrator and one service per robot, all clients of the router.
# The router enforces the access control in ./acl, made (with every password, so
# keep it private and out of version control) by
#   zenfdi acl configs/paper-simulation.yaml --run-id paper-simulation --out acl
# Run it (it ends with the run and exits with the orchestrator's code):
#   docker compose up --build --abort-on-container-exit --exit-code-from orchestrator
# Results land in ./results/paper-simulation; each up replaces them once its new results are complete (copy them away to keep them).
name: zenfdi-paper-simulation
services:
  router:
    image: zenfdi:latest
    build: .
    command:
    - router
    - --listen
    - tcp/0.0.0.0:7447
    - --acl
    - /etc/zenfdi/acl
    - --name
    - main
    init: true
    stop_grace_period: 5s
    ports:
    - 7447:7447
    volumes:
    - ./acl:/etc/zenfdi/acl:ro
  orchestrator:
    image: zenfdi:latest
    pull_policy: never
    command:
    - run
    - /app/configs/paper-simulation.yaml
    - --out
    - /results/paper-simulation
    - --launch
    - none
    - --run-id
    - paper-simulation
    - --connect
    - tcp/router:7447
    - --wait
    - '120'
    - --force
    - --credentials
    - /run/secrets/orchestrator
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
    secrets:
    - orchestrator
    volumes:
    - ./results:/results
    - ./configs:/app/configs:ro
  plant:
    image: zenfdi:latest
    pull_policy: never
    command:
    - plant
    - --run
    - paper-simulation
    - --connect
    - tcp/router:7447
    - --wait
    - '120'
    - --exit-with-orchestrator
    - --credentials
    - /run/secrets/plant
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
    secrets:
    - plant
  agent-1:
    image: zenfdi:latest
    pull_policy: never
    command:
    - agent
    - --robot
    - '1'
    - --run
    - paper-simulation
    - --connect
    - tcp/router:7447
    - --wait
    - '120'
    - --exit-with-orchestrator
    - --credentials
    - /run/secrets/robot-1
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
    secrets:
    - robot-1
  agent-2:
    image: zenfdi:latest
    pull_policy: never
    command:
    - agent
    - --robot
    - '2'
    - --run
    - paper-simulation
    - --connect
    - tcp/router:7447
    - --wait
    - '120'
    - --exit-with-orchestrator
    - --credentials
    - /run/secrets/robot-2
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
    secrets:
    - robot-2
  agent-3:
    image: zenfdi:latest
    pull_policy: never
    command:
    - agent
    - --robot
    - '3'
    - --run
    - paper-simulation
    - --connect
    - tcp/router:7447
    - --wait
    - '120'
    - --exit-with-orchestrator
    - --credentials
    - /run/secrets/robot-3
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
    secrets:
    - robot-3
  agent-4:
    image: zenfdi:latest
    pull_policy: never
    command:
    - agent
    - --robot
    - '4'
    - --run
    - paper-simulation
    - --connect
    - tcp/router:7447
    - --wait
    - '120'
    - --exit-with-orchestrator
    - --credentials
    - /run/secrets/robot-4
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
    secrets:
    - robot-4
  agent-5:
    image: zenfdi:latest
    pull_policy: never
    command:
    - agent
    - --robot
    - '5'
    - --run
    - paper-simulation
    - --connect
    - tcp/router:7447
    - --wait
    - '120'
    - --exit-with-orchestrator
    - --credentials
    - /run/secrets/robot-5
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
    secrets:
    - robot-5
secrets:
  orchestrator:
    file: ./acl/credentials/orchestrator
  plant:
    file: ./acl/credentials/plant
  robot-1:
    file: ./acl/credentials/robot-1
  robot-2:
    file: ./acl/credentials/robot-2
  robot-3:
    file: ./acl/credentials/robot-3
  robot-4:
    file: ./acl/credentials/robot-4
  robot-5:
    file: ./acl/credentials/robot-5
