# AWS SAM template: the container image of Containerfile.lambda behind a Function URL
# (payload format 2.0, the same events as an API Gateway HTTP API).
#   sam build && sam deploy --guided
AWSTemplateFormatVersion: "2010-09-09"
Transform: AWS::Serverless-2016-10-31
Parameters:
  ApiKey:
    Type: String
    NoEcho: true
    Description: Bearer token clients must send (Authorization header)
Resources:
  MpcFunction:
    Type: AWS::Serverless::Function
    Properties:
      PackageType: Image
      Architectures: [x86_64]
      # 3538 MB and above give two vCPUs, which the horizons of one request use.
      MemorySize: 3538
      # The function answers 503 itself at 2.5 s.
      Timeout: 3
      Environment:
        Variables:
          MPC_API_KEY: !Ref ApiKey
      FunctionUrlConfig:
        AuthType: NONE
    Metadata:
      Dockerfile: mpc-function/deploy/Containerfile.lambda
      DockerContext: ../..
      DockerTag: latest
Outputs:
  Url:
    Value: !GetAtt MpcFunctionUrl.FunctionUrl
