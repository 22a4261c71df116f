# docker-compose for scenario 'paper-simulation': made by
#   zenfdi compose configs/paper-simulation.yaml --run-id paper-simulation
# One Zenoh router, the plant, the orchestrator and one service per robot, all clients of the router.
#   docker compose up --build        (results land in ./results/<run id>)
name: zenfdi-paper-simulation
services:
  router:
    image: zenfdi:latest
    build: .
    command:
    - router
    - --listen
    - tcp/0.0.0.0:7447
    init: true
    stop_grace_period: 5s
    ports:
    - 7447:7447
  orchestrator:
    image: zenfdi:latest
    build: .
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
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
    volumes:
    - ./results:/results
    - ./configs:/app/configs:ro
  plant:
    image: zenfdi:latest
    build: .
    command:
    - plant
    - --run
    - paper-simulation
    - --connect
    - tcp/router:7447
    - --wait
    - '120'
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
  agent-1:
    image: zenfdi:latest
    build: .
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
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
  agent-2:
    image: zenfdi:latest
    build: .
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
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
  agent-3:
    image: zenfdi:latest
    build: .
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
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
  agent-4:
    image: zenfdi:latest
    build: .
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
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
  agent-5:
    image: zenfdi:latest
    build: .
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
    init: true
    stop_grace_period: 5s
    depends_on:
    - router
